//! Calibration of sensor-to-joint alignment (SEED §6 and its improvements).
//!
//! - [`single_axis`]: the thesis's correction (matrix `M` and scale `k` from one rotation about
//!   one axis, applied to the x and y rates), kept so the methods can be compared.
//! - [`alignment`]: least-squares sensor → joint (or segment) rotation and gyro scale from one or
//!   more known rotations (Wahba/Kabsch by SVD), and the general 3×3 matrix (scale, cross-axis
//!   coupling, misalignment) by linear least squares from three or more independent rotations.
//!   Accumulated streaming, no heap.
//! - [`hinge`]: hinge-axis estimation from arbitrary motion of the two sensors across a joint
//!   (gyro constraint `‖ω₁ × j₁‖ = ‖ω₂ × j₂‖`, Seel et al. 2014; Olsson et al. 2020), over a
//!   caller-provided slice, with a quality figure and a verdict when the motion was not rich
//!   enough.
//! - [`magnetic`]: magnetometer hard- and soft-iron calibration from readings taken while the
//!   sensor is turned through many orientations (sphere or ellipsoid fit, streaming, no heap).
//!
//! Every solver returns a [`CalibError`] instead of a result it cannot support.

use core::fmt;

pub mod alignment;
pub mod hinge;
pub mod magnetic;
pub mod single_axis;

/// Why a calibration could not produce a result.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum CalibError {
    /// Too few usable samples (or rotations).
    TooFewSamples {
        /// Usable samples seen.
        got: usize,
        /// Samples needed.
        needed: usize,
    },
    /// An input value was NaN or infinite (at this sample index, when known).
    NonFinite {
        /// Index of the offending sample or argument.
        index: usize,
    },
    /// The motion did not excite the quantity to be estimated: `ratio` is the smallest over the
    /// largest singular value (or eigenvalue) of the relevant matrix, below `min_ratio`.
    NotExcited {
        /// Observed ratio.
        ratio: f32,
        /// Required ratio.
        min_ratio: f32,
    },
    /// The measured rotation is zero or degenerate (e.g. both peaks are 0 in the single-axis
    /// method, or the true angle is 0).
    Degenerate,
    /// A numerical decomposition failed to converge.
    NoConvergence,
    /// The readings do not agree with one model: only `kept` of `of` fit it.
    Inconsistent {
        /// Readings that agree.
        kept: usize,
        /// Readings in all.
        of: usize,
    },
    /// A fitted quantity lies outside what the model accepts as plausible.
    OutOfRange {
        /// What was fitted.
        quantity: &'static str,
        /// Its value.
        value: f32,
        /// The largest accepted value.
        limit: f32,
    },
}

impl fmt::Display for CalibError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::TooFewSamples { got, needed } => {
                write!(
                    f,
                    "calibration: {got} usable samples, at least {needed} needed"
                )
            }
            Self::NonFinite { index } => {
                write!(f, "calibration: non-finite input at sample {index}")
            }
            Self::NotExcited { ratio, min_ratio } => write!(
                f,
                "calibration: motion not rich enough (excitation ratio {ratio:.3e} < {min_ratio:.3e})"
            ),
            Self::Degenerate => f.write_str("calibration: degenerate input (zero rotation)"),
            Self::NoConvergence => f.write_str("calibration: numerical solver did not converge"),
            Self::Inconsistent { kept, of } => write!(
                f,
                "calibration: only {kept} of {of} readings agree with one model (a disturbed field?)"
            ),
            Self::OutOfRange {
                quantity,
                value,
                limit,
            } => write!(
                f,
                "calibration: {quantity} {value:.3} is beyond the plausible {limit:.3}"
            ),
        }
    }
}

impl core::error::Error for CalibError {}
