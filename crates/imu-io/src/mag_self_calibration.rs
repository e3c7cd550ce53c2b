//! Magnetometer calibration from a recording's own motion, before it is processed: what
//! `imu-cli replay` does by default (`--mag-calibration auto`) and the GUI's playback of a
//! recording, so both front ends give the same estimates.
//!
//! One pass of the [`Session`] pipeline over the file (no tracker, no rows;
//! [`SessionConfig::collect_mag`]) collects each sensor's magnetometer readings, and
//! [`imu_core::calib::magnetic::fit_trimmed`] fits hard and soft iron to them (default
//! criteria, [`MagModel::Auto`]). Accepted fits join the configuration's calibration for the
//! sensors whose calibration does not already correct the magnetometer; refused ones leave the
//! readings as they are. Nothing is read when the recording cannot carry magnetometer readings
//! (an imu-csv file without `mag` columns, raw records whose sensor model has no magnetometer).

use std::ops::ControlFlow;
use std::path::Path;

use imu_core::calib::CalibError;
use imu_core::calib::magnetic::{MagCriteria, MagFit, MagModel, fit_trimmed};
use imu_core::pipeline::Calibration;

use crate::calibration::{CalibrationFile, SensorCalibration};
use crate::error::Result;
use crate::session::{PassProgress, Session, SessionConfig};
use crate::sources::open_file;

/// What the pass did for one sensor with magnetometer readings.
#[derive(Debug, Clone, PartialEq)]
pub struct MagSelfCalibration {
    /// Sensor name.
    pub sensor: String,
    /// Readings collected (at most [`crate::session::MAG_READINGS_MAX`], evenly thinned).
    pub readings: usize,
    /// The fit, now in the configuration's calibration; or why there is none.
    pub fit: std::result::Result<MagFit, CalibError>,
}

impl MagSelfCalibration {
    /// One line for a user: what was calibrated, or why not.
    pub fn describe(&self) -> String {
        match &self.fit {
            Ok(f) => format!(
                "magnetometer of '{}': {} from the recording's own motion ({})",
                self.sensor,
                fit_model_words(f),
                fit_summary(f, self.readings)
            ),
            Err(e) => format!(
                "magnetometer of '{}': used uncalibrated, the recording does not calibrate it ({e}){}",
                self.sensor,
                refusal_hint(e)
            ),
        }
    }
}

/// What an accepted fit calibrated: "hard and soft iron calibrated" or "hard iron calibrated".
pub fn fit_model_words(f: &MagFit) -> &'static str {
    match f.model {
        MagModel::HardAndSoftIron => "hard and soft iron calibrated",
        _ => "hard iron calibrated",
    }
}

/// The numbers behind an accepted fit of `readings` readings, for a parenthesis: readings
/// kept, spread and the field magnitude's relative spread before → after.
pub fn fit_summary(f: &MagFit, readings: usize) -> String {
    format!(
        "{} of {} readings, spread {:.2}; magnitude spread {:.2} % → {:.2} %",
        f.samples,
        readings,
        f.spread,
        100.0 * f.residual_rel_before,
        100.0 * f.residual_rel
    )
}

/// What to do about a refused magnetometer calibration, as a parenthesis to append to its
/// message (empty when there is no advice).
pub fn refusal_hint(e: &CalibError) -> &'static str {
    match e {
        CalibError::NotExcited { .. } => {
            " (the ratio is the spread of the readings: turn the sensor through more orientations)"
        }
        CalibError::OutOfRange { quantity, .. } if quantity.starts_with("uncertainty") => {
            " (turn the sensor through more orientations)"
        }
        CalibError::OutOfRange { quantity, .. } if quantity.contains("magnitude") => {
            " (the field is not the same everywhere the sensor moved: calibrate away from iron and magnets)"
        }
        _ => "",
    }
}

/// Runs the pass over `input` with `cfg` and adds the accepted fits to `cfg.calibration`;
/// returns one entry per sensor it looked at (sensors already calibrated are skipped).
///
/// `progress` is told how far the pass has got ([`Session::feed_all`]); when it returns
/// [`ControlFlow::Break`] the pass stops, `cfg` is left as it was and the result is `Ok(None)`
/// (a front end whose user gave up waiting).
pub fn calibrate_magnetometers(
    input: &Path,
    cfg: &mut SessionConfig,
    progress: &mut dyn FnMut(PassProgress) -> ControlFlow<()>,
) -> Result<Option<Vec<MagSelfCalibration>>> {
    let mut source = open_file(input)?;
    let may_have_mag = match source.csv_layout() {
        Some(layout) => layout.sensors.iter().any(|s| s.has_mag()),
        None => std::iter::once(&cfg.pipeline)
            .chain(cfg.module_pipelines.values())
            .any(|p| p.mag_model != imu_core::pipeline::MagModel::None),
    };
    if !may_have_mag {
        return Ok(Some(Vec::new()));
    }
    let mut session = Session::new(cfg.first_pass(true), source.info(), source.csv_layout())?;
    if !session.feed_all(source.as_mut(), progress)? {
        return Ok(None);
    }
    session.finish()?;
    let mut done = Vec::new();
    for (name, readings) in session.mag_readings() {
        let calibrated = cfg
            .calibration
            .as_ref()
            .and_then(|c| c.sensor.get(&name))
            .is_some_and(|c| c.pipeline().corrects_mag());
        if calibrated {
            continue;
        }
        let fit = fit_trimmed(readings, MagModel::Auto, &MagCriteria::default());
        if let Ok(f) = &fit {
            let file = cfg.calibration.get_or_insert_with(CalibrationFile::default);
            file.sensor
                .entry(name.clone())
                .or_insert_with(|| SensorCalibration::from_pipeline(&Calibration::NONE))
                .set_mag_fit(f);
        }
        done.push(MagSelfCalibration {
            sensor: name,
            readings: readings.len(),
            fit,
        });
    }
    Ok(Some(done))
}
