//! Hinge axes fitted to a recording's whole motion before it is processed: what `imu-cli
//! replay` does and the GUI's playback of a recording, so both front ends give the same joint
//! angles from the first row (a live source cannot look ahead: it estimates online,
//! [`AxisEstimation::Online`]).
//!
//! One pass of the [`Session`] pipeline over the file in [`AxisEstimation::CollectOnly`] (clean
//! gyro and specific-force pairs per hinge, no tracker, no rows), then
//! [`imu_core::calib::hinge`] per hinge ([`Session::estimate_hinge_axes`]) for
//! - the hinges the chain gives no axis (both sides are fitted; the fit is used even when its
//!   verdict is not `Reliable`, with a warning, since the hinge has no other axis), and
//! - the hinges whose child axis alone is known (declared, or from the calibration file without
//!   `axis_parent`): only the parent side is taken, and only from a `Reliable` fit whose child
//!   axis confirms the known one ([`MAX_KNOWN_CHILD_DEVIATION_DEG`]); otherwise that side
//!   follows from the start relation, as without the pass.
//!
//! [`apply_hinge_fits`] puts the chosen estimates into [`SessionConfig::hinge_axes`] and turns
//! axis estimation off (everything estimable was estimated from the whole file), returning one
//! [`HingeNote`] per hinge for the front end to show.

use std::ops::ControlFlow;
use std::path::Path;

use imu_core::calib::hinge::HingeVerdict;

use crate::error::Result;
use crate::session::{AxisEstimation, HingeAxisEstimate, PassProgress, Session, SessionConfig};
use crate::sources::open_file;

/// Largest angle (degrees) between a hinge's given child axis and the child axis of the fit
/// whose parent side would be used with it. Beyond it the fit is not of the hinge as given (a
/// mount or a declaration that far off, or a fit of too little motion: before the joint-rate
/// criterion of `HingeParams::min_joint_rate_rad_s`, the simulated arm's 2 s start rest gave a
/// `Reliable` elbow fit 31° off its axis), and the pair would make no sense. The simulated
/// chains' 2°-misaligned modules put the fits 0.2–2° off.
pub const MAX_KNOWN_CHILD_DEVIATION_DEG: f32 = 10.0;

/// One hinge's fit from the pass (or why there is none).
#[derive(Debug, Clone)]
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
/// ([`HingeAxisEstimate::fit_axis_child`] is `Some`). `Ok(Some(empty))` when axis estimation
/// is off or every hinge has both sides of its axis (nothing is read then). `progress` is told
/// how far the pass has got; when it returns [`ControlFlow::Break`] the pass stops and the
/// result is `Ok(None)`.
pub fn hinge_axes_over_file(
    input: &Path,
    cfg: &SessionConfig,
    progress: &mut dyn FnMut(PassProgress) -> ControlFlow<()>,
) -> Result<Option<Vec<HingeFit>>> {
    if cfg.axis_estimation == AxisEstimation::Off {
        return Ok(Some(Vec::new()));
    }
    let mut source = open_file(input)?;
    let mut session = Session::new(cfg.first_pass(false), source.info(), source.csv_layout())?;
    let child_only = session.hinges_without_parent_axis();
    if session.hinges_without_axis().is_empty() && child_only.is_empty() {
        return Ok(Some(Vec::new()));
    }
    if !session.feed_all(source.as_mut(), progress)? {
        return Ok(None);
    }
    session.finish()?;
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

/// How a front end should show a [`HingeNote`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NoteLevel {
    /// What was done (a quiet front end may leave it out).
    Info,
    /// The joint's angle may be wrong or missing: always shown.
    Warning,
}

/// What the pass decided for one hinge, in a sentence.
#[derive(Debug, Clone, PartialEq)]
pub struct HingeNote {
    /// The joint.
    pub joint: String,
    /// How to show it.
    pub level: NoteLevel,
    /// Whether the fit is now in [`SessionConfig::hinge_axes`].
    pub used: bool,
    /// The sentence (starts with `hinge NAME:`; no "warning:" prefix).
    pub text: String,
}

/// Puts the fits `fits` (from [`hinge_axes_over_file`]) to use in `cfg` as the module docs say,
/// turns axis estimation off, and says what was decided for each hinge.
pub fn apply_hinge_fits(cfg: &mut SessionConfig, fits: Vec<HingeFit>) -> Vec<HingeNote> {
    if fits.is_empty() {
        return Vec::new();
    }
    let mut notes = Vec::with_capacity(fits.len());
    for HingeFit {
        name,
        child_axis_known,
        fit,
    } in fits
    {
        let (level, used, text) = match fit {
            Ok(est) if est.fit_axis_child.is_some() => {
                let deviation_deg = est.known_child_deviation_deg().unwrap_or(0.0);
                if deviation_deg > MAX_KNOWN_CHILD_DEVIATION_DEG {
                    (
                        NoteLevel::Info,
                        false,
                        format!(
                            "hinge {name}: the motion's fit does not confirm the given axis (its child axis is {deviation_deg:.1} deg from it, more than {MAX_KNOWN_CHILD_DEVIATION_DEG} deg), so its parent side is not used; it follows from the start relation: {}",
                            est.describe()
                        ),
                    )
                } else if est.fit.verdict == HingeVerdict::Reliable {
                    let text = format!(
                        "hinge {name}: parent side of the given axis estimated from the motion: {}",
                        est.describe()
                    );
                    cfg.hinge_axes.insert(name.clone(), est);
                    (NoteLevel::Info, true, text)
                } else {
                    (
                        NoteLevel::Info,
                        false,
                        format!(
                            "hinge {name}: the motion does not determine the parent side of the given axis ({:?}); it follows from the start relation: {}",
                            est.fit.verdict,
                            est.describe()
                        ),
                    )
                }
            }
            Ok(est) => {
                let note = if est.fit.verdict == HingeVerdict::Reliable {
                    (
                        NoteLevel::Info,
                        true,
                        format!("hinge {name}: estimated {}", est.describe()),
                    )
                } else {
                    (
                        NoteLevel::Warning,
                        true,
                        format!(
                            "hinge {name}: the estimated axis is NOT reliable ({:?}) but is used; its angle may be wrong (declare `axis` in the chain file, or record more varied motion): {}",
                            est.fit.verdict,
                            est.describe()
                        ),
                    )
                };
                cfg.hinge_axes.insert(name.clone(), est);
                note
            }
            Err(e) if child_axis_known => (
                NoteLevel::Info,
                false,
                format!(
                    "hinge {name}: no parent side of the given axis could be estimated ({e}); it follows from the start relation"
                ),
            ),
            Err(e) => (
                NoteLevel::Warning,
                false,
                format!("hinge {name}: no axis could be estimated ({e}); its angle stays NaN"),
            ),
        };
        notes.push(HingeNote {
            joint: name,
            level,
            used,
            text,
        });
    }
    // Everything estimable was estimated from the whole file.
    cfg.axis_estimation = AxisEstimation::Off;
    notes
}

/// [`hinge_axes_over_file`] then [`apply_hinge_fits`]: `Ok(None)` when `progress` stopped the
/// pass (`cfg` is then as it was).
pub fn estimate_hinge_axes_first(
    input: &Path,
    cfg: &mut SessionConfig,
    progress: &mut dyn FnMut(PassProgress) -> ControlFlow<()>,
) -> Result<Option<Vec<HingeNote>>> {
    Ok(hinge_axes_over_file(input, cfg, progress)?.map(|fits| apply_hinge_fits(cfg, fits)))
}
