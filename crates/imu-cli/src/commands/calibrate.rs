//! `imu-cli calibrate`: gyro bias and noise (and accelerometer rest mean and noise) from a rest
//! segment with H2's static calibrator; from a single-axis move, each sensor's rotation axis
//! (principal axis of the bias-corrected rate) and, per hinge joint turned alone: the sensor's
//! mount when the chain declares the hinge axis (H3's Wahba/Kabsch alignment of the measured axis
//! to the declared one), else the hinge axis itself. The move gives the axis no sign: it is the
//! declared axis's (`mount · axis` pointing its way) or, undeclared, the replay's own estimate's
//! convention (largest component positive in the child segment frame). Hinges that the chain
//! gives no axis and that no move segment calibrated get the axis the session estimated from the
//! whole recording's motion (`imu_core::calib::hinge`, written only with a `Reliable` verdict),
//! on both sides (`axis` and `axis_parent`: what `replay` itself would use). From a
//! magnetometer segment (`--mag`), each magnetometer's hard-iron offset and soft-iron matrix
//! (`imu_core::calib::magnetic::fit_trimmed`: fitted twice, the second time without the
//! readings the first fit puts beyond three times its residual, e.g. near a magnet). Written as
//! the calibration file `record`, `replay` and the GUI accept.
use std::time::Duration;

use anyhow::{Context, Result, bail};
use imu_core::calib::alignment::{AlignmentAccumulator, DEFAULT_MIN_RATIO};
use imu_core::calib::hinge::HingeVerdict;
use imu_core::calib::magnetic::{MagCriteria, MagModel, fit_trimmed};
use imu_core::chain::Kind;
use imu_core::pipeline::Calibration;
use imu_core::rest::{CalibrationCriteria, StaticCalibrator};
use imu_io::calibration::{CalibrationFile, JointCalibration, SensorCalibration, principal_axis};
use imu_io::hinge_first_pass::{HingeFit, hinge_axes_over_file};
use imu_io::session::{Session, SessionConfig};
use imu_io::sources::open_file;
use nalgebra::Vector3;

use crate::cli::{CalibrateArgs, MagFitArg};
use crate::common::{mag_refusal_hint, session_config};

/// Parses `START:END` (seconds).
pub fn parse_window(s: &str, what: &str) -> Result<(f64, f64)> {
    let (a, b) = s
        .split_once(':')
        .with_context(|| format!("--{what} '{s}': expected START:END in seconds"))?;
    let a: f64 = a
        .trim()
        .parse()
        .with_context(|| format!("--{what} '{s}': START is not a number"))?;
    let b: f64 = b
        .trim()
        .parse()
        .with_context(|| format!("--{what} '{s}': END is not a number"))?;
    if !(a.is_finite() && b.is_finite() && b > a && a >= 0.0) {
        bail!("--{what} '{s}': need 0 <= START < END");
    }
    Ok((a, b))
}

/// Entry point.
pub fn run(a: &CalibrateArgs) -> Result<()> {
    let to_stdout = a.out.as_os_str() == "-";
    if !to_stdout {
        crate::common::check_output_dir(&a.out)?;
        if a.out.is_dir() {
            bail!(
                "{}: is a directory; --out names the calibration file to write",
                a.out.display()
            );
        }
        let mut inputs = vec![("the input recording", a.input.as_path())];
        if let Some(c) = &a.processing.chain {
            inputs.push(("the --chain file", c.as_path()));
        }
        if let Some(c) = &a.processing.calibration {
            inputs.push(("the --calibration file", c.as_path()));
        }
        crate::common::refuse_overwriting(&inputs, &a.out)?;
    }
    // `--rest none`: no gyro bias or noise (e.g. a magnetometer-only calibration of a
    // recording that never rests); the file then says "unknown" for them.
    let rest = if a.rest.trim().eq_ignore_ascii_case("none") {
        None
    } else {
        Some(parse_window(&a.rest, "rest")?)
    };
    let mv = a
        .move_segment
        .as_deref()
        .map(|m| parse_window(m, "move"))
        .transpose()?;
    let mag_window = a
        .mag_segment
        .as_deref()
        .map(|m| parse_window(m, "mag"))
        .transpose()?;
    if rest.is_none() && mv.is_none() && mag_window.is_none() {
        bail!("--rest none without --move or --mag: nothing to calibrate");
    }
    // (`ProcessingArgs` is shared with replay and record; two of its options mean nothing here.)
    if let Some(c) = &a.processing.calibration {
        eprintln!(
            "note: calibrate measures from scratch: --calibration {} is not used",
            c.display()
        );
    }
    if a.processing.mag_heading {
        eprintln!(
            "note: --mag-heading changes only the tracking of spherical joints; it has no effect on calibrate"
        );
    }
    let mut source = open_file(&a.input)?;
    let mut cfg = session_config(&a.processing, source.as_ref())?;
    cfg.collect_ticks = true;
    cfg.mcap_samples = false;
    cfg.calibration = None; // measure from scratch
    let axis_cfg = cfg.clone();
    // What the pipeline's own calibrator collects (the GUI's and eval's): its median output
    // before bias removal, so the spike a thesis module throws during the rest is the median's,
    // not the calibration's. With no bias removed, that is the tick's `clean` sample.
    cfg.lone_bias_from_filter = false;
    for pc in std::iter::once(&mut cfg.pipeline).chain(cfg.module_pipelines.values_mut()) {
        pc.bias_tracking = imu_core::pipeline::BiasTracking::Off;
    }
    let mut session = Session::new(cfg, source.info(), source.csv_layout())?;
    let mut calibrators: Vec<StaticCalibrator> = Vec::new();
    let mut moves: Vec<Vec<[f32; 3]>> = Vec::new();
    let mut mags: Vec<Vec<[f32; 3]>> = Vec::new();
    let mut biases: Vec<Option<[f32; 3]>> = Vec::new();
    let mut t_first: Option<f64> = None;
    let mut t_end = 0.0f64;
    let mut finished_rest = false;
    let mut handle = |session: &mut Session| {
        for tick in session.drain_ticks() {
            let t0 = *t_first.get_or_insert(tick.t_s);
            let t = tick.t_s - t0;
            t_end = t_end.max(t);
            let n = tick.sensors.len();
            if calibrators.len() < n {
                calibrators.resize_with(n, StaticCalibrator::new);
                moves.resize_with(n, Vec::new);
                mags.resize_with(n, Vec::new);
                biases.resize(n, None);
            }
            // (A stale record repeats the module's previous sample: not a new reading.)
            let stale = |s: &&imu_io::session::SensorTick| {
                s.clean.flags.contains(imu_core::SampleFlags::STALE)
            };
            for s in tick
                .sensors
                .iter()
                .filter(|s| s.updated)
                .filter(|s| !stale(s))
            {
                let c = &s.clean;
                if rest.is_some_and(|(r0, r1)| t >= r0 && t <= r1) {
                    calibrators[s.sensor].push(c.t_us, c.gyr_rad_s, c.acc_m_s2);
                }
                if let Some((m0, m1)) = mv {
                    if t >= m0 && t <= m1 {
                        moves[s.sensor].push(c.gyr_rad_s);
                    }
                }
                if let Some((m0, m1)) = mag_window {
                    if t >= m0 && t <= m1 && c.mag.iter().all(|v| v.is_finite()) {
                        mags[s.sensor].push(c.mag);
                    }
                }
            }
            if rest.is_none_or(|(_, r1)| t > r1) {
                finished_rest = true;
            }
        }
    };
    while let Some(ev) = source.next_event(Duration::ZERO)? {
        session.feed(ev)?;
        handle(&mut session);
    }
    session.finish()?;
    handle(&mut session);
    if t_first.is_none() {
        bail!(
            "{}: no samples in the recording (nothing to calibrate)",
            a.input.display()
        );
    }
    // A segment the recording does not reach is a mistake, not an empty calibration.
    for (what, window) in [("rest", rest), ("move", mv), ("mag", mag_window)] {
        if let Some((w0, _)) = window.filter(|(w0, _)| *w0 > t_end) {
            bail!(
                "{}: the --{what} segment starts at {w0:.3} s, after the recording ends ({t_end:.3} s from its first sample)",
                a.input.display()
            );
        }
    }
    if let (false, Some((_, r1))) = (finished_rest, rest) {
        eprintln!("note: the recording ends before the rest segment does ({r1:.3} s)");
    }
    let names = session.sensor_names();
    let mut file = CalibrationFile::default();
    let criteria = CalibrationCriteria::default();
    for (i, name) in names.iter().enumerate() {
        let Some(cal) = calibrators.get(i) else {
            continue;
        };
        let (pc, rest_samples) = match rest {
            Some((r0, r1)) => {
                let sc = cal.finish(&criteria).map_err(|e| {
                    anyhow::anyhow!(
                        "{}: sensor '{name}': rest segment {r0:.3}..{r1:.3} s refused as a calibration: {e}",
                        a.input.display(),
                    )
                })?;
                let outliers = sc.outliers();
                if outliers > 0 {
                    eprintln!(
                        "sensor '{name}': {outliers} isolated outlier reading(s) left out of the rest statistics (gyro x y z {:?}, accelerometer x y z {:?})",
                        sc.gyr_outliers, sc.acc_outliers
                    );
                }
                (Calibration::from(&sc), Some(sc.samples))
            }
            None => (Calibration::NONE, None),
        };
        let mut entry = SensorCalibration::from_pipeline(&pc);
        entry.rest_samples = rest_samples;
        biases[i] = Some(pc.gyr_bias_rad_s);
        if mv.is_some() {
            let corrected: Vec<[f32; 3]> = moves[i]
                .iter()
                .map(|w| core::array::from_fn(|k| w[k] - pc.gyr_bias_rad_s[k]))
                .collect();
            entry.move_axis = principal_axis(&corrected);
        }
        file.sensor.insert(name.clone(), entry);
    }
    if let Some(window) = mag_window {
        mag_calibration(a, window, &names, &mags, &mut file)?;
    }
    if mv.is_some() {
        let chain = session.chain().clone();
        for j in chain.spec.joints() {
            if !matches!(j.kind, Kind::Hinge { .. }) {
                continue;
            }
            let (Some(child), Some(parent)) =
                (chain.spec.segment(j.child), chain.spec.segment(j.parent))
            else {
                continue;
            };
            let ci = names.iter().position(|n| n == child.sensor.as_str());
            let pi = names.iter().position(|n| n == parent.sensor.as_str());
            let (Some(ci), Some(pi)) = (ci, pi) else {
                continue;
            };
            let mean_rate = |i: usize| {
                let b = biases[i].unwrap_or([0.0; 3]);
                let v = &moves[i];
                v.iter()
                    .map(|w| {
                        (0..3)
                            .map(|k| (w[k] - b[k]).powi(2))
                            .filter(|x| x.is_finite())
                            .sum::<f32>()
                            .sqrt()
                    })
                    .sum::<f32>()
                    / v.len().max(1) as f32
            };
            let (rc, rp) = (mean_rate(ci), mean_rate(pi));
            let axis = file
                .sensor
                .get(child.sensor.as_str())
                .and_then(|c| c.move_axis);
            let declared = match j.kind {
                Kind::Hinge { axis } => axis,
                Kind::Spherical => None,
            };
            // The move measures the axis up to its sign (`principal_axis` applies a convention
            // in the sensor frame); the sign that counts is the segment frame's. With a
            // declared axis: the one `child.mount · axis` shares with it (the smaller rotation
            // for the mount fit; the move's direction must not decide, or a joint turned
            // negative gets a mount turned 180°). Without: the replay's own estimate's
            // convention (`AxisEstimation`: largest component positive in the child segment
            // frame), so that `calibrate` and a plain `replay` agree.
            // (A measured axis about perpendicular to the declared one, as the chain's mount
            // puts it, leaves both signs a quarter turn away: the sensor frame's convention
            // stays.)
            let axis = axis.map(|ax| {
                let a_seg = child.mount * Vector3::from(ax);
                let flip = match declared {
                    Some(decl) => a_seg.dot(&decl) < -0.1,
                    None => a_seg[a_seg.iamax()] < 0.0,
                };
                if flip { ax.map(|v| -v + 0.0) } else { ax }
            });
            if let (Some(ax), Some(entry)) = (axis, file.sensor.get_mut(child.sensor.as_str())) {
                entry.move_axis = Some(ax);
            }
            match (axis, declared) {
                (Some(ax), Some(decl)) if rc > 2.0 * rp => {
                    // The chain knows the hinge axis in the segment frame: the move measures it
                    // in the sensor frame, and the rotation between the two is the sensor's
                    // mount (the thesis's single-axis correction; H3's Wahba/Kabsch fit).
                    let b = biases[ci].unwrap_or([0.0; 3]);
                    let mut acc = AlignmentAccumulator::new();
                    for w in &moves[ci] {
                        let ws: [f32; 3] = core::array::from_fn(|k| {
                            let v = w[k] - b[k];
                            if v.is_finite() { v } else { 0.0 }
                        });
                        let along = ws[0] * ax[0] + ws[1] * ax[1] + ws[2] * ax[2];
                        let wr = [decl.x * along, decl.y * along, decl.z * along];
                        acc.add(ws, wr)
                            .map_err(|e| anyhow::anyhow!("joint '{}': {e}", j.name))?;
                    }
                    let fit = acc
                        .solve_rotation(DEFAULT_MIN_RATIO)
                        .map_err(|e| anyhow::anyhow!("joint '{}': mount fit: {e}", j.name))?;
                    let q = fit.rotation;
                    if let Some(entry) = file.sensor.get_mut(child.sensor.as_str()) {
                        // (+ 0.0: no "-0.0" in the file.)
                        entry.mount = Some([q.w, q.i, q.j, q.k].map(|v| v + 0.0));
                    }
                    eprintln!(
                        "joint '{}': mount of sensor '{}' from the move (rms residual {:.4} rad/s, gyro scale {:.4})",
                        j.name, child.sensor, fit.rms_residual, fit.scale
                    );
                }
                (Some(ax), None) if rc > 2.0 * rp => {
                    let a_seg = child.mount * Vector3::new(ax[0], ax[1], ax[2]);
                    file.joint.insert(
                        j.name.as_str().to_string(),
                        // The move turns the child alone: it tells nothing of the parent side
                        // (the replay estimates that from the motion, or derives it).
                        JointCalibration::child_axis([a_seg.x, a_seg.y, a_seg.z]),
                    );
                }
                _ => eprintln!(
                    "joint '{}': no axis (the move segment must turn this joint alone: child {:.3} rad/s, parent {:.3} rad/s)",
                    j.name, rc, rp
                ),
            }
        }
    }
    hinge_axes_from_motion(a, axis_cfg, &mut file)?;
    if to_stdout {
        use std::io::Write;
        std::io::stdout()
            .write_all(file.to_toml().as_bytes())
            .context("stdout: cannot write the calibration")?;
    } else {
        // Written whole, then renamed over an existing file: a failed write never leaves a
        // truncated calibration in its place.
        let out = crate::common::OutputFile::new(&a.out);
        std::fs::write(out.path(), file.to_toml())
            .with_context(|| format!("{}: cannot write", out.path().display()))?;
        out.commit()?;
    }
    eprintln!(
        "wrote {} ({} sensor(s), {} joint axis/axes)",
        if to_stdout {
            "the calibration to stdout".to_string()
        } else {
            a.out.display().to_string()
        },
        file.sensor.len(),
        file.joint.len()
    );
    Ok(())
}

/// Each sensor's magnetometer fit over the `--mag` segment, into `file`. A sensor without
/// magnetometer readings there is skipped; one whose fit is refused gets a line on stderr; an
/// error when no sensor could be calibrated.
fn mag_calibration(
    a: &CalibrateArgs,
    window: (f64, f64),
    names: &[String],
    mags: &[Vec<[f32; 3]>],
    file: &mut CalibrationFile,
) -> Result<()> {
    let model = match a.mag_model {
        MagFitArg::Auto => MagModel::Auto,
        MagFitArg::Hard => MagModel::HardIron,
        MagFitArg::Soft => MagModel::HardAndSoftIron,
    };
    let criteria = MagCriteria::default();
    let mut done = 0;
    let mut refused = Vec::new();
    for (i, name) in names.iter().enumerate() {
        let readings = mags.get(i).map_or(&[][..], Vec::as_slice);
        if readings.is_empty() {
            continue;
        }
        let fit = fit_trimmed(readings, model, &criteria);
        match fit {
            Ok(f) => {
                let Some(entry) = file.sensor.get_mut(name) else {
                    continue;
                };
                entry.set_mag_fit(&f);
                let what = match f.model {
                    MagModel::HardAndSoftIron => "hard and soft iron",
                    _ => "hard iron",
                };
                eprintln!(
                    "sensor '{name}': magnetometer {what} from {} of {} readings (spread {:.2}): \
                     offset [{:.4}, {:.4}, {:.4}], field {:.4}, magnitude spread {:.2} % → {:.2} %",
                    f.samples,
                    readings.len(),
                    f.spread,
                    f.hard_iron[0],
                    f.hard_iron[1],
                    f.hard_iron[2],
                    f.field_norm,
                    100.0 * f.residual_rel_before,
                    100.0 * f.residual_rel
                );
                done += 1;
            }
            Err(e) => {
                let hint = mag_refusal_hint(&e);
                eprintln!("sensor '{name}': no magnetometer calibration: {e}{hint}");
                refused.push(format!("'{name}': {e}{hint}"));
            }
        }
    }
    if done == 0 {
        if refused.is_empty() {
            bail!(
                "{}: --mag {:.3}:{:.3}: no sensor has magnetometer readings in the segment",
                a.input.display(),
                window.0,
                window.1
            );
        }
        bail!(
            "{}: --mag {:.3}:{:.3}: no magnetometer could be calibrated: {}",
            a.input.display(),
            window.0,
            window.1,
            refused.join("; ")
        );
    }
    Ok(())
}

/// Axes of the chain's axis-less hinges that no move segment calibrated, from the motion of the
/// whole recording: a second pass collects clean rate pairs (`AxisEstimation::CollectOnly`, as
/// `replay`'s first pass) and `imu_core::calib::hinge` fits them. Only `Reliable` fits are
/// written, with both sides of the axis (`axis`, `axis_parent`); every such hinge gets a line
/// on stderr.
fn hinge_axes_from_motion(
    a: &CalibrateArgs,
    cfg: SessionConfig,
    file: &mut CalibrationFile,
) -> Result<()> {
    let axis_less = cfg.chain.as_ref().is_some_and(|c| {
        c.spec
            .joints()
            .iter()
            .any(|j| matches!(j.kind, Kind::Hinge { axis: None }))
    });
    if !axis_less {
        return Ok(());
    }
    // (The pass cannot be stopped here: `None` does not happen.)
    let estimates =
        hinge_axes_over_file(&a.input, &cfg, &mut |_| std::ops::ControlFlow::Continue(()))?
            .unwrap_or_default();
    for HingeFit {
        name,
        child_axis_known,
        fit: r,
    } in estimates
    {
        // (A hinge the chain gives an axis had only its parent side fitted, which `replay`
        // does itself.)
        if file.joint.contains_key(&name) || child_axis_known {
            continue;
        }
        match r {
            Ok(e) if e.fit.verdict == HingeVerdict::Reliable => {
                eprintln!(
                    "joint '{name}': hinge axis from the motion: {}",
                    e.describe()
                );
                // Both sides of the one fit, as `replay` would set them itself.
                file.joint.insert(
                    name,
                    JointCalibration {
                        axis: e.axis_child,
                        axis_parent: Some(e.axis_parent),
                    },
                );
            }
            Ok(e) => eprintln!(
                "joint '{name}': no axis written: the motion does not determine it ({})",
                e.describe()
            ),
            Err(why) => eprintln!("joint '{name}': no axis written: {why}"),
        }
    }
    Ok(())
}
