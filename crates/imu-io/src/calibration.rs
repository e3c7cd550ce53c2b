//! Calibration files (TOML): what `imu-cli calibrate` writes and `record`, `replay` and the GUI
//! accept with `--calibration`.
//!
//! ```toml
//! format = "imu-chain-calibration"
//! version = 1
//!
//! [sensor.imu]                       # one table per sensor (column prefix / m<N>)
//! gyr_bias_rad_s = [0.001, -0.002, 0.0]   # subtracted before filtering, rad/s, sensor frame
//! gyr_var_rad2_s2 = [1e-6, 1e-6, nan]     # gyro noise variance, (rad/s)^2; nan = unknown
//! acc_rest_mean_m_s2 = [0.1, 0.0, 9.8]    # mean specific force at rest, m/s^2
//! acc_var_m2_s4 = [1e-4, 1e-4, 1e-4]      # accelerometer noise variance, (m/s^2)^2
//! rest_samples = 500                      # optional: how many samples the rest segment had
//! move_axis = [1.0, 0.0, 0.0]             # optional: principal rotation axis of the single-axis
//!                                         # move, unit, sensor frame; its sign is a convention
//!                                         # (the hinge's, see `principal_axis`), not the move's
//! mount = [1.0, 0.0, 0.0, 0.0]            # optional: sensor -> segment rotation [w,x,y,z],
//!                                         # overrides the chain's `mount`
//! mag_hard_iron = [12.1, -3.4, 30.2]      # optional: magnetometer offset b (its own unit)
//! mag_soft_iron = [[1.02, 0.01, 0.0], [0.01, 0.97, 0.0], [0.0, 0.0, 1.01]]
//!                                         # optional: soft-iron matrix W (row-major); the
//!                                         # pipeline's field is W·(m − b)
//! mag_field_norm = 49.8                   # optional, informational: ‖W·(m − b)‖ of the fit
//! mag_residual_rel = 0.004                # optional, informational: its relative RMS spread
//!
//! [joint.elbow]
//! axis = [1.0, 0.0, 0.0]                  # hinge axis, unit, child segment frame (overrides the
//!                                         # chain's `axis`)
//! axis_parent = [0.0, 1.0, 0.0]           # optional: the same axis in the parent segment frame,
//!                                         # sign matching `axis` (the child turns about it
//!                                         # right-handed); without it the tracker takes the
//!                                         # parent side from the start relation, whose relative
//!                                         # heading is assumed
//! ```
//! `imu-cli calibrate` writes `axis_parent` for a hinge whose axis it estimated from the motion
//! (both sides come out of one fit, `imu_core::calib::hinge`); `record`, `replay` and the GUI
//! then set both sides on the tracker (`Tracker::set_hinge_axes`), as `replay` does with the
//! axes it estimates itself. Files without it (older ones, or axes from `--move`) still load.
//! The first four keys and the two `mag_` matrices are [`imu_core::pipeline::Calibration`]
//! field by field (absent matrices: no magnetometer correction).

use std::collections::BTreeMap;
use std::path::Path;

use imu_core::pipeline::Calibration;
use serde::{Deserialize, Serialize};

use crate::chain_toml::line_of;
use crate::error::{Error, Result, io_err};

/// The `format` value of a calibration file.
pub const FORMAT: &str = "imu-chain-calibration";

/// One sensor's calibration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorCalibration {
    /// Gyro bias per axis, rad/s.
    pub gyr_bias_rad_s: [f32; 3],
    /// Gyro noise variance per axis, (rad/s)²; NaN = unknown.
    pub gyr_var_rad2_s2: [f32; 3],
    /// Mean specific force at rest, m/s²; NaN = unknown.
    pub acc_rest_mean_m_s2: [f32; 3],
    /// Accelerometer noise variance, (m/s²)²; NaN = unknown.
    pub acc_var_m2_s4: [f32; 3],
    /// Samples in the rest segment.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rest_samples: Option<u32>,
    /// Principal rotation axis of the single-axis move (unit, sensor frame). Its sign is a
    /// convention, not the move's direction: [`principal_axis`]'s, or for the child sensor of a
    /// hinge the one `imu-cli calibrate` chose for the hinge axis.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub move_axis: Option<[f32; 3]>,
    /// Sensor → segment rotation `[w, x, y, z]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mount: Option<[f32; 4]>,
    /// Magnetometer hard-iron offset `b`, the magnetometer's unit, sensor frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mag_hard_iron: Option<[f32; 3]>,
    /// Magnetometer soft-iron correction `W`, row-major (`W·(m − b)`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mag_soft_iron: Option<[[f32; 3]; 3]>,
    /// Field magnitude after the correction (informational).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mag_field_norm: Option<f32>,
    /// Relative RMS spread of the corrected magnitude over the fit's samples (informational).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mag_residual_rel: Option<f32>,
}

impl SensorCalibration {
    /// From the pipeline's calibration struct.
    pub fn from_pipeline(c: &Calibration) -> Self {
        Self {
            gyr_bias_rad_s: c.gyr_bias_rad_s,
            gyr_var_rad2_s2: c.gyr_var_rad2_s2,
            acc_rest_mean_m_s2: c.acc_rest_mean_m_s2,
            acc_var_m2_s4: c.acc_var_m2_s4,
            rest_samples: None,
            move_axis: None,
            mount: None,
            mag_hard_iron: c.corrects_mag().then_some(c.mag_hard_iron),
            mag_soft_iron: c.corrects_mag().then_some(c.mag_soft_iron),
            mag_field_norm: None,
            mag_residual_rel: None,
        }
    }

    /// Sets the four `mag_` fields from a magnetometer fit.
    pub fn set_mag_fit(&mut self, f: &imu_core::calib::magnetic::MagFit) {
        self.mag_hard_iron = Some(f.hard_iron);
        self.mag_soft_iron = Some(f.soft_iron);
        self.mag_field_norm = Some(f.field_norm);
        self.mag_residual_rel = Some(f.residual_rel);
    }

    /// The pipeline's calibration struct.
    pub fn pipeline(&self) -> Calibration {
        Calibration {
            gyr_bias_rad_s: self
                .gyr_bias_rad_s
                .map(|b| if b.is_finite() { b } else { 0.0 }),
            gyr_var_rad2_s2: self.gyr_var_rad2_s2,
            acc_rest_mean_m_s2: self.acc_rest_mean_m_s2,
            acc_var_m2_s4: self.acc_var_m2_s4,
            mag_hard_iron: self.mag_hard_iron.unwrap_or([0.0; 3]),
            mag_soft_iron: self
                .mag_soft_iron
                .unwrap_or(imu_core::pipeline::MAG_SOFT_IRON_NONE),
        }
    }
}

/// One joint's calibration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointCalibration {
    /// Hinge axis, unit, child segment frame.
    pub axis: [f32; 3],
    /// The same hinge axis in the parent segment frame (unit, sign consistent with `axis`), when
    /// known: estimated from the motion together with `axis`. `None`: the tracker derives it
    /// from the start relation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axis_parent: Option<[f32; 3]>,
}

impl JointCalibration {
    /// A hinge axis known on the child side only (child segment frame).
    pub fn child_axis(axis: [f32; 3]) -> Self {
        Self {
            axis,
            axis_parent: None,
        }
    }
}

/// The line (1-based) of `key` in the table `[joint.NAME]` of `text`, if it can be found.
fn joint_key_line(text: &str, name: &str, key: &str) -> Option<u64> {
    let headers = [format!("[joint.{name}]"), format!("[joint.\"{name}\"]")];
    let mut in_table = false;
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if t.starts_with('[') {
            in_table = headers.iter().any(|h| t.starts_with(h.as_str()));
            continue;
        }
        if in_table
            && t.strip_prefix(key)
                .is_some_and(|rest| rest.trim_start().starts_with('='))
        {
            return Some(i as u64 + 1);
        }
    }
    None
}

/// A calibration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationFile {
    /// Always [`FORMAT`].
    pub format: String,
    /// Format version, 1.
    pub version: u32,
    /// Per sensor name.
    #[serde(default)]
    pub sensor: BTreeMap<String, SensorCalibration>,
    /// Per joint name.
    #[serde(default)]
    pub joint: BTreeMap<String, JointCalibration>,
}

impl Default for CalibrationFile {
    fn default() -> Self {
        Self {
            format: FORMAT.into(),
            version: 1,
            sensor: BTreeMap::new(),
            joint: BTreeMap::new(),
        }
    }
}

impl CalibrationFile {
    /// Reads and checks a file.
    pub fn load(path: impl AsRef<Path>) -> Result<(Self, String)> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| io_err(path, "read", e))?;
        Ok((Self::parse(path, &text)?, text))
    }

    /// Parses TOML text; `path` is used in messages.
    pub fn parse(path: &Path, text: &str) -> Result<Self> {
        if let Ok(v) = text.parse::<toml::Table>()
            && !v.contains_key("format")
            && (v.contains_key("segment") || v.contains_key("joint"))
        {
            return Err(Error::Toml {
                path: path.to_path_buf(),
                line: None,
                key: String::new(),
                message: format!(
                    "this is a chain file (it has [[segment]] / [[joint]] tables), not a calibration (format = \"{FORMAT}\"); give it as --chain"
                ),
            });
        }
        let f: Self = toml::from_str(text).map_err(|e| Error::Toml {
            path: path.to_path_buf(),
            line: e.span().map(|s| line_of(text, s.start)),
            key: crate::chain_toml::key_of(&e, text),
            message: e.message().trim().to_string(),
        })?;
        if f.format != FORMAT {
            return Err(Error::Toml {
                path: path.to_path_buf(),
                line: None,
                key: "format".into(),
                message: format!("expected \"{FORMAT}\", found \"{}\"", f.format),
            });
        }
        if f.version != 1 {
            return Err(Error::Toml {
                path: path.to_path_buf(),
                line: None,
                key: "version".into(),
                message: format!("version {} is not supported (this tool reads 1)", f.version),
            });
        }
        for (name, c) in &f.sensor {
            let bad = |key: &str, message: String| Error::Toml {
                path: path.to_path_buf(),
                line: None,
                key: format!("sensor.{name}.{key}"),
                message,
            };
            if let Some(b) = c.mag_hard_iron {
                if !b.iter().all(|v| v.is_finite()) {
                    return Err(bad(
                        "mag_hard_iron",
                        format!("{b:?}: every value must be finite"),
                    ));
                }
            }
            if let Some(w) = c.mag_soft_iron {
                if !w.iter().flatten().all(|v| v.is_finite()) {
                    return Err(bad(
                        "mag_soft_iron",
                        format!("{w:?}: every value must be finite"),
                    ));
                }
                let det = nalgebra::Matrix3::from_fn(|r, k| f64::from(w[r][k])).determinant();
                if det <= 1e-6 {
                    return Err(bad(
                        "mag_soft_iron",
                        format!("{w:?}: determinant {det:.3e}, a correction needs a positive one"),
                    ));
                }
            }
        }
        for (name, j) in &f.joint {
            let axes =
                std::iter::once(("axis", Some(j.axis))).chain([("axis_parent", j.axis_parent)]);
            for (key, axis) in axes {
                let Some(a) = axis else { continue };
                let norm = a.iter().map(|v| v * v).sum::<f32>().sqrt();
                if !(norm.is_finite() && norm >= imu_core::chain::MIN_AXIS_NORM) {
                    return Err(Error::Toml {
                        path: path.to_path_buf(),
                        line: joint_key_line(text, name, key),
                        key: format!("joint.{name}.{key}"),
                        message: format!("{a:?}: an axis needs finite values and a length > 0"),
                    });
                }
            }
        }
        Ok(f)
    }

    /// TOML text.
    pub fn to_toml(&self) -> String {
        let mut s = String::from(
            "# imu-chain calibration (written by imu-cli calibrate; docs: imu_io::calibration)\n",
        );
        s.push_str(&toml::to_string(self).unwrap_or_default());
        s
    }
}

/// Principal rotation axis of a set of angular-rate vectors (the eigenvector of `Σ ω ωᵀ` with
/// the largest eigenvalue), unit, in the frame of the rates. A hinge axis has no sign of its own
/// and the move's direction must not give it one (a move that turns the joint negative would
/// flip the axis): the sign is a convention, the largest-magnitude component positive. A caller
/// that knows the axis in another frame (a chain's declared `axis`) chooses the sign there.
/// NaN components count as 0 (a 2-axis gyro gives an axis in its x-y plane). `None` with fewer
/// than 10 rates or no rotation.
pub fn principal_axis(rates: &[[f32; 3]]) -> Option<[f32; 3]> {
    if rates.len() < 10 {
        return None;
    }
    let mut m = nalgebra::Matrix3::<f64>::zeros();
    for r in rates {
        let v = nalgebra::Vector3::from(r.map(|x| if x.is_finite() { f64::from(x) } else { 0.0 }));
        m += v * v.transpose();
    }
    let eig = nalgebra::SymmetricEigen::new(m);
    let (k, lmax) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .fold((0, f64::MIN), |a, (i, &l)| if l > a.1 { (i, l) } else { a });
    if lmax <= 1e-12 {
        return None;
    }
    let mut axis = eig.eigenvectors.column(k).into_owned();
    if axis[axis.iamax()] < 0.0 {
        axis = -axis;
    }
    // (+0.0 rather than −0.0 in a written file.)
    Some([axis.x, axis.y, axis.z].map(|v| v as f32 + 0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_with_nan() {
        let mut f = CalibrationFile::default();
        let mut c = SensorCalibration::from_pipeline(&Calibration::NONE);
        c.gyr_bias_rad_s = [0.01, -0.02, 0.0];
        c.move_axis = Some([0.0, 1.0, 0.0]);
        f.sensor.insert("imu".into(), c);
        f.joint.insert(
            "elbow".into(),
            JointCalibration::child_axis([1.0, 0.0, 0.0]),
        );
        f.joint.insert(
            "knee".into(),
            JointCalibration {
                axis: [0.0, 1.0, 0.0],
                axis_parent: Some([0.0, 0.6, 0.8]),
            },
        );
        let text = f.to_toml();
        let back = CalibrationFile::parse(Path::new("c.toml"), &text).unwrap();
        assert_eq!(back.sensor["imu"].gyr_bias_rad_s, c.gyr_bias_rad_s);
        assert!(back.sensor["imu"].gyr_var_rad2_s2[0].is_nan());
        assert_eq!(back.joint["elbow"].axis, [1.0, 0.0, 0.0]);
        assert_eq!(back.joint["elbow"].axis_parent, None);
        assert!(!text.contains("axis_parent = [1"), "{text}");
        assert_eq!(back.joint["knee"].axis_parent, Some([0.0, 0.6, 0.8]));
        // A file of before `axis_parent` loads; a bad parent axis is named with its line.
        let old = "format = \"imu-chain-calibration\"\nversion = 1\n[joint.knee]\naxis = [0.0, 1.0, 0.0]\n";
        assert_eq!(
            CalibrationFile::parse(Path::new("c.toml"), old)
                .unwrap()
                .joint["knee"],
            JointCalibration::child_axis([0.0, 1.0, 0.0])
        );
        let e = CalibrationFile::parse(
            Path::new("c.toml"),
            &format!("{old}axis_parent = [0.0, 0.0, 0.0]\n"),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.starts_with("c.toml:5:") && e.contains("joint.knee.axis_parent"),
            "{e}"
        );
        let e = CalibrationFile::parse(Path::new("c.toml"), &format!("{old}axis_parent = 1\n"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("c.toml:5:"), "{e}");
        let e = CalibrationFile::parse(
            Path::new("c.toml"),
            &text.replace("gyr_bias_rad_s", "gyro_bias"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.starts_with("c.toml:") && e.contains("gyro_bias"), "{e}");
        let e = CalibrationFile::parse(Path::new("c.toml"), "format = \"x\"\nversion = 1\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("key 'format'"), "{e}");
    }

    #[test]
    fn magnetometer_fields_round_trip_and_are_checked() {
        let w = [[1.02, 0.01, 0.0], [0.01, 0.97, 0.0], [0.0, 0.0, 1.01]];
        let mut f = CalibrationFile::default();
        let mut c = SensorCalibration::from_pipeline(&Calibration::NONE);
        assert_eq!((c.mag_hard_iron, c.mag_soft_iron), (None, None));
        c.mag_hard_iron = Some([12.0, -3.5, 30.25]);
        c.mag_soft_iron = Some(w);
        c.mag_field_norm = Some(49.5);
        f.sensor.insert("imu".into(), c);
        let text = f.to_toml();
        let back = CalibrationFile::parse(Path::new("c.toml"), &text).unwrap();
        let p = back.sensor["imu"].pipeline();
        assert_eq!((p.mag_hard_iron, p.mag_soft_iron), ([12.0, -3.5, 30.25], w));
        assert_eq!(SensorCalibration::from_pipeline(&p).mag_soft_iron, Some(w));
        // A file without them: no correction.
        let none = SensorCalibration::from_pipeline(&Calibration::NONE).pipeline();
        assert!(!none.corrects_mag());
        let e = CalibrationFile::parse(Path::new("c.toml"), &text.replace("0.97", "-0.97"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("sensor.imu.mag_soft_iron") && e.contains("determinant"),
            "{e}"
        );
        let e = CalibrationFile::parse(Path::new("c.toml"), &text.replace("-3.5", "nan"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("sensor.imu.mag_hard_iron") && e.contains("finite"),
            "{e}"
        );
    }

    #[test]
    fn a_chain_file_given_as_calibration_is_named_as_such() {
        let chain = "[[segment]]\nname = \"thigh\"\nsensor = \"femur\"\n\n[[joint]]\nname = \"knee\"\nparent = \"thigh\"\nchild = \"shank\"\nkind = \"hinge\"\naxis = [0.0, 1.0, 0.0]\n";
        let e = CalibrationFile::parse(Path::new("knee.toml"), chain)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("knee.toml: this is a chain file") && e.contains("give it as --chain"),
            "{e}"
        );
    }

    #[test]
    fn principal_axis_of_a_hinge_move() {
        let axis = nalgebra::Vector3::new(0.6f32, 0.0, 0.8);
        let rates: Vec<[f32; 3]> = (0..200)
            .map(|k| {
                let w = (k as f32 * 0.05).sin() + 0.3;
                let noise = [(k % 7) as f32 * 1e-3, -((k % 5) as f32) * 1e-3, 0.0];
                [
                    axis.x * w + noise[0],
                    axis.y * w + noise[1],
                    axis.z * w + noise[2],
                ]
            })
            .collect();
        let a = principal_axis(&rates).unwrap();
        let dot = a[0] * 0.6 + a[2] * 0.8;
        assert!(dot > 0.999, "{a:?}");
        // The sign is the convention's, not the move's: the same move backwards (J5 of the
        // thesis's experiment 1 turns 0 → −90°) gives the same axis.
        let backwards: Vec<[f32; 3]> = rates.iter().map(|w| w.map(|v| -v)).collect();
        assert_eq!(principal_axis(&backwards), Some(a));
        let neg: Vec<[f32; 3]> = (0..50)
            .map(|k| [-0.1 * (k as f32 + 1.0), 0.0, 0.0])
            .collect();
        assert_eq!(principal_axis(&neg), Some([1.0, 0.0, 0.0]));
        assert_eq!(principal_axis(&[[0.0; 3]; 20]), None);
    }
}
