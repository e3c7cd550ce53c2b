//! Hinge-axis estimation from arbitrary motion of the two sensors across a joint.
//!
//! For a hinge, the child's rate is the parent's plus a rotation about the axis, so the parts
//! of the two rates *perpendicular* to the axis have equal length whatever the relative
//! orientation (Seel, Schauer & Raisch 2012; Seel et al. 2014; Olsson et al. 2020):
//!
//! `e_k = ‖ω₁,k × j₁‖ − ‖ω₂,k × j₂‖ = 0`,
//!
//! with `j₁` the axis in the parent sensor's frame and `j₂` in the child sensor's frame.
//! [`estimate_hinge_axes`] minimises `Σ e_k²` by Gauss–Newton with step halving, over a
//! caller-provided slice of rate pairs (several passes; with the `alloc` feature the usable pairs are
//! prepared once on the heap, without it each pass filters the slice again). Each unit axis is updated in
//! its own tangent plane (`j ← normalize(j + a·u + b·v)`, `u, v ⊥ j`), so there is no
//! coordinate singularity (spherical coordinates have one at the poles); nine axis-aligned
//! starts are tried and the best is refined.
//!
//! **Gravity.** Where a pair carries both sensors' specific forces, the fit also uses the
//! axis's inclination, which is the same seen from either segment: with `g₁, g₂` the unit
//! specific forces (gravity in the sensor frames when the accelerations are small),
//! `f_k = w·(j₁·g₁,k − j₂·g₂,k) = 0`, weighted by `w =` [`HingeParams::gravity_weight`] × the
//! RMS rate (a sine of inclination mismatch counts like that fraction of the rate). Readings
//! whose magnitude is more than [`HingeParams::gravity_tolerance`] off 1 g are left out of it.
//! On a soft hinge the gyro cost alone is nearly flat along one direction of the parent axis:
//! on the Movella DOT knee1 log the gyro-only fit puts the femur-side axis 12.6° from the axis
//! the two sensors' VQF-9D orientations imply (`R₁ᵀR₂·j₂` averaged; `scripts/knee_axis_check.py`),
//! with the gravity term 0.5° (`tests/kin_real_data.rs`), while the RMS gyro residual grows
//! only from 0.474 to 0.502 rad/s. The gravity term depends on the relative sign of
//! `j₂`, so with it every start is tried with both signs of `j₂`.
//!
//! **Quality.** The result carries the RMS residual (rad/s), the eigenvalue ratio of the
//! normal matrix `JᵀJ` (how evenly the motion excites all four axis directions), and an
//! approximate 1-σ angle of each axis (`√(σ²·tr((JᵀJ)⁻¹)` per axis, `σ²` = residual variance).
//! [`HingeVerdict`] says whether to trust it: a parent that never rotates off the axis (e.g.
//! a fixed upper arm with only the elbow moving) leaves `j₁` undetermined, and the verdict is
//! [`HingeVerdict::WeakExcitation`], and so is a joint that hardly turns relative to its
//! segments' common motion ([`HingeParams::min_joint_rate_rad_s`]); a large residual relative
//! to the rates means the joint is not a hinge (or the data are bad): [`HingeVerdict::PoorFit`].
//!
//! **Signs.** The constraint holds for `±j₁` and `±j₂` independently. `j₁` is returned with its
//! largest component positive. The sign of `j₂` relative to `j₁` is chosen so that the axial
//! rates `ω₁·j₁` and `ω₂·j₂` correlate positively (the child shares the parent's rotation about
//! the axis); [`HingeAxisFit::sign_correlation`] is the normalised correlation, near 0 when the
//! parent hardly rotates about the axis (then the sign is a guess). Where the pairs carry
//! specific forces, gravity decides instead when that correlation is weak (< 0.3) and the
//! accelerometers' components along the axes clearly anti-correlate (< −0.5; for a hinge
//! `g₁·j₁ = g₂·j₂`): [`HingeAxisFit::gravity_sign_correlation`]. With a known relative
//! orientation, [`HingeAxisFit::resolve_sign_with_rotation`] fixes it exactly.

use nalgebra::{Matrix4, UnitQuaternion, Vector3, Vector4};

use super::CalibError;
use crate::types::{ImuSample, STANDARD_GRAVITY_M_S2};

/// One sample: both sensors' rates (and, optionally, specific forces) at (about) the same time,
/// each in its own sensor frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GyroPair {
    /// Parent sensor's rate, rad/s, parent sensor frame.
    pub parent_rad_s: [f32; 3],
    /// Child sensor's rate, rad/s, child sensor frame.
    pub child_rad_s: [f32; 3],
    /// Parent sensor's specific force, m/s², parent sensor frame; `NAN` = none (rates only).
    pub parent_acc_m_s2: [f32; 3],
    /// Child sensor's specific force, m/s², child sensor frame; `NAN` = none.
    pub child_acc_m_s2: [f32; 3],
}

impl GyroPair {
    /// A pair of rates only (the gravity term of the fit skips it).
    pub const fn rates(parent_rad_s: [f32; 3], child_rad_s: [f32; 3]) -> Self {
        Self {
            parent_rad_s,
            child_rad_s,
            parent_acc_m_s2: [f32::NAN; 3],
            child_acc_m_s2: [f32::NAN; 3],
        }
    }

    /// The pair of two simultaneous samples (parent first): both rates and both specific forces,
    /// each in its own sensor frame.
    pub const fn from_samples(parent: &ImuSample, child: &ImuSample) -> Self {
        Self::rates(parent.gyr_rad_s, child.gyr_rad_s).with_acc(parent.acc_m_s2, child.acc_m_s2)
    }

    /// This pair with both sensors' specific forces (m/s², each in its sensor frame).
    pub const fn with_acc(mut self, parent_acc_m_s2: [f32; 3], child_acc_m_s2: [f32; 3]) -> Self {
        self.parent_acc_m_s2 = parent_acc_m_s2;
        self.child_acc_m_s2 = child_acc_m_s2;
        self
    }
}

/// Settings of [`estimate_hinge_axes`]. Every field names its unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HingeParams {
    /// Gauss–Newton iterations for the refined start.
    pub max_iterations: usize,
    /// Iterations for each of the nine starts before the best one is refined.
    pub start_iterations: usize,
    /// Pairs where both rates are below this (rad/s) carry no information and are skipped.
    pub min_rate_rad_s: f32,
    /// Fewest usable pairs.
    pub min_samples: usize,
    /// Stop when the update is below this (rad).
    pub tolerance_rad: f32,
    /// Verdict: smallest acceptable eigenvalue ratio of `JᵀJ`.
    pub min_excitation_ratio: f32,
    /// Verdict: largest acceptable 1-σ axis angle (rad).
    pub max_axis_sigma_rad: f32,
    /// Verdict: smallest acceptable RMS joint rate `ω₂·j₂ − ω₁·j₁` over the used pairs (rad/s).
    /// A joint that hardly turns while its segments move together leaves the axis free along
    /// `j₁ = R·j₂` (every such pair fits a rigid motion); the statistical `axis_sigma_rad` does
    /// not see that, because the residual is then set by the sensors' bias and scale errors,
    /// not by noise. Measured with `imu-cli replay` of the simulated chain5 and human-arm runs
    /// cut to 4 and 6 s (`simulate --seconds`) with the chain's axes removed: joints turned by
    /// a few degrees gave 0.04–0.09 rad/s and axes 35–83° off with σ below 2°; every fit of the
    /// 6–60 s runs within 11° of the true axis read 0.24–0.77 rad/s.
    pub min_joint_rate_rad_s: f32,
    /// Verdict: largest acceptable RMS residual relative to the RMS rate (dimensionless).
    /// Exact hinges with gyro noise give a few percent; human knees (soft tissue, a little
    /// rotation and ab/adduction, 60 Hz sampling) about 0.25–0.3 (the Movella DOT knee logs);
    /// a free 3-DOF joint about 0.45.
    pub max_relative_residual: f32,
    /// Weight of the inclination residual relative to the RMS rate (dimensionless; 0 = rates
    /// only). See the module docs.
    pub gravity_weight: f32,
    /// Specific forces whose magnitude differs from 1 g by more than this fraction are left out
    /// of the inclination residual (dimensionless).
    pub gravity_tolerance: f32,
}

impl Default for HingeParams {
    fn default() -> Self {
        Self {
            max_iterations: 50,
            start_iterations: 4,
            min_rate_rad_s: 0.05,
            min_samples: 50,
            tolerance_rad: 1e-6,
            min_excitation_ratio: 1e-3,
            max_axis_sigma_rad: 2.0_f32.to_radians(),
            min_joint_rate_rad_s: 0.15,
            max_relative_residual: 0.35,
            gravity_weight: 1.0,
            gravity_tolerance: 0.2,
        }
    }
}

/// Whether a hinge-axis estimate can be trusted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum HingeVerdict {
    /// Excitation and fit are adequate.
    Reliable,
    /// The motion did not excite every axis direction (one of the axes is poorly determined).
    WeakExcitation,
    /// The residual is large for the rates seen: not a hinge, or bad data.
    PoorFit,
}

/// Result of [`estimate_hinge_axes`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HingeAxisFit {
    /// Unit axis in the parent sensor frame.
    pub axis_parent: [f32; 3],
    /// Unit axis in the child sensor frame.
    pub axis_child: [f32; 3],
    /// RMS of `e_k`, rad/s.
    pub rms_residual_rad_s: f32,
    /// RMS of the rates over the used pairs, rad/s (scale for the residual).
    pub rms_rate_rad_s: f32,
    /// RMS of the joint rate `ω₂·j₂ − ω₁·j₁` over the used pairs, rad/s (after the sign
    /// choice): how much the joint itself turned. For axes off the true ones along the fit's
    /// free direction it reads less than the true joint rate, never more.
    pub rms_joint_rate_rad_s: f32,
    /// Smallest over largest eigenvalue of `JᵀJ` at the solution.
    pub excitation_ratio: f32,
    /// Approximate 1-σ angle of `[axis_parent, axis_child]`, rad (`INFINITY` if singular).
    pub axis_sigma_rad: [f32; 2],
    /// Normalised correlation of the axial rates used for the sign of `axis_child`, in [−1, 1]
    /// after the choice it is ≥ 0; near 0 = sign undetermined.
    pub sign_correlation: f32,
    /// Normalised correlation of the two specific forces' components along the axes (≥ 0 when
    /// the chosen relative sign agrees with gravity; near 0 = a horizontal axis, no
    /// information; 0 without specific forces).
    pub gravity_sign_correlation: f32,
    /// Pairs used.
    pub samples_used: usize,
    /// Gauss–Newton iterations of the refined start.
    pub iterations: usize,
    /// Whether to trust the estimate.
    pub verdict: HingeVerdict,
}

impl HingeAxisFit {
    /// Fixes the sign of `axis_child` with the known relative orientation `q_pc` (child sensor
    /// → parent sensor): the two axes must point the same way, `(R_pc·j₂)·j₁ > 0`.
    pub fn resolve_sign_with_rotation(&mut self, q_pc: &UnitQuaternion<f32>) {
        let j1 = Vector3::from(self.axis_parent);
        let j2 = Vector3::from(self.axis_child);
        if (q_pc * j2).dot(&j1) < 0.0 {
            self.axis_child = (-j2).into();
        }
    }
}

/// Two unit vectors perpendicular to the unit `j` and to each other.
fn tangent_basis(j: &Vector3<f32>) -> (Vector3<f32>, Vector3<f32>) {
    let helper = if j.x.abs() < 0.6 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = j.cross(&helper).normalize();
    let v = j.cross(&u);
    (u, v)
}

/// What the fit needs besides the pairs: the rate gate and the gravity term's weight and gate.
#[derive(Debug, Clone, Copy)]
struct Problem<'a> {
    items: Items<'a>,
    min_rate: f32,
    /// `gravity_weight × RMS rate` (rad/s); 0 = no gravity term.
    gravity_w: f32,
    gravity_tolerance: f32,
}

/// A usable pair: both rates, and both unit specific forces where the gravity term uses them.
type Usable = (
    Vector3<f32>,
    Vector3<f32>,
    Option<(Vector3<f32>, Vector3<f32>)>,
);

/// The pairs a [`Problem`] iterates over: the caller's, filtered at every pass, or (with a heap)
/// the usable ones prepared once. Both give the same values in the same order, so the same fit.
#[derive(Debug, Clone, Copy)]
enum Items<'a> {
    Raw(&'a [GyroPair]),
    #[cfg(any(test, feature = "alloc"))]
    Ready(&'a [Usable]),
}

impl Problem<'_> {
    fn usable(&self, p: &GyroPair) -> Option<Usable> {
        let w1 = Vector3::from(p.parent_rad_s);
        let w2 = Vector3::from(p.child_rad_s);
        if !(w1.iter().chain(w2.iter()).all(|v| v.is_finite())) {
            return None;
        }
        let m2 = self.min_rate * self.min_rate;
        if w1.norm_squared() < m2 && w2.norm_squared() < m2 {
            return None;
        }
        let unit_g = |a: &[f32; 3]| {
            let a = Vector3::from(*a);
            let n = a.norm();
            (n.is_finite() && f32::abs(n / STANDARD_GRAVITY_M_S2 - 1.0) <= self.gravity_tolerance)
                .then(|| a / n)
        };
        let g = if self.gravity_w > 0.0 {
            unit_g(&p.parent_acc_m_s2).zip(unit_g(&p.child_acc_m_s2))
        } else {
            None
        };
        Some((w1, w2, g))
    }

    /// Calls `f` with each pair the fit uses, in order. (One loop per kind of [`Items`], so
    /// the prepared pairs' loop has no filtering in it.)
    #[inline]
    fn for_each(&self, mut f: impl FnMut(&Usable)) {
        match self.items {
            Items::Raw(pairs) => {
                for p in pairs {
                    if let Some(u) = self.usable(p) {
                        f(&u);
                    }
                }
            }
            #[cfg(any(test, feature = "alloc"))]
            Items::Ready(ready) => ready.iter().for_each(f),
        }
    }

    /// Total cost and its gyro part.
    /// The inclination residual `w·(j₁·g₁ − j₂·g₂)` of one pair's unit gravity directions.
    fn gravity_residual(
        &self,
        j1: &Vector3<f32>,
        j2: &Vector3<f32>,
        g1: &Vector3<f32>,
        g2: &Vector3<f32>,
    ) -> f32 {
        self.gravity_w * (j1.dot(g1) - j2.dot(g2))
    }

    fn cost(&self, j1: &Vector3<f32>, j2: &Vector3<f32>) -> (f32, f32) {
        let (mut all, mut gyro) = (0.0, 0.0);
        self.for_each(|(w1, w2, g)| {
            let e = w1.cross(j1).norm() - w2.cross(j2).norm();
            gyro += e * e;
            if let Some((g1, g2)) = g {
                let f = self.gravity_residual(j1, j2, g1, g2);
                all += f * f;
            }
        });
        (all + gyro, gyro)
    }

    fn normal_equations(&self, j1: &Vector3<f32>, j2: &Vector3<f32>) -> Normal {
        let (b1, b2) = (tangent_basis(j1), tangent_basis(j2));
        let mut ne = Normal {
            h: Matrix4::zeros(),
            g: Vector4::zeros(),
            cost: 0.0,
            n: 0,
            rows: 0,
        };
        // `JᵀJ` is symmetric: its upper triangle is summed (row-major, 10 entries) and mirrored
        // at the end, the same sums as the full outer products (`a·b = b·a` exactly).
        let mut upper = [0.0f32; 10];
        let mut add = |e: f32, jac: Vector4<f32>| {
            let mut k = 0;
            for r in 0..4 {
                for c in r..4 {
                    upper[k] += jac[r] * jac[c];
                    k += 1;
                }
            }
            ne.g += jac * e;
            ne.cost += e * e;
            ne.rows += 1;
        };
        let mut n = 0;
        self.for_each(|(w1, w2, g)| {
            let (e, jac) = residual(w1, w2, j1, j2, &b1, &b2);
            add(e, jac);
            if let Some((g1, g2)) = g {
                let k = self.gravity_w;
                add(
                    self.gravity_residual(j1, j2, g1, g2),
                    Vector4::new(
                        k * b1.0.dot(g1),
                        k * b1.1.dot(g1),
                        -k * b2.0.dot(g2),
                        -k * b2.1.dot(g2),
                    ),
                );
            }
            n += 1;
        });
        ne.n = n;
        let mut k = 0;
        for r in 0..4 {
            for c in r..4 {
                ne.h[(r, c)] = upper[k];
                ne.h[(c, r)] = upper[k];
                k += 1;
            }
        }
        ne
    }
}

/// Residual and its 4-gradient (tangent coordinates a₁, b₁, a₂, b₂) for one pair.
fn residual(
    w1: &Vector3<f32>,
    w2: &Vector3<f32>,
    j1: &Vector3<f32>,
    j2: &Vector3<f32>,
    b1: &(Vector3<f32>, Vector3<f32>),
    b2: &(Vector3<f32>, Vector3<f32>),
) -> (f32, Vector4<f32>) {
    let c1 = w1.cross(j1);
    let c2 = w2.cross(j2);
    let (n1, n2) = (c1.norm(), c2.norm());
    let g1 = if n1 > 1e-9 {
        c1.cross(w1) / n1
    } else {
        Vector3::zeros()
    };
    let g2 = if n2 > 1e-9 {
        c2.cross(w2) / n2
    } else {
        Vector3::zeros()
    };
    (
        n1 - n2,
        Vector4::new(g1.dot(&b1.0), g1.dot(&b1.1), -g2.dot(&b2.0), -g2.dot(&b2.1)),
    )
}

struct Normal {
    h: Matrix4<f32>,
    g: Vector4<f32>,
    cost: f32,
    /// Pairs used.
    n: usize,
    /// Residual rows (a pair with gravity gives two).
    rows: usize,
}

fn retract(j: &Vector3<f32>, basis: &(Vector3<f32>, Vector3<f32>), a: f32, b: f32) -> Vector3<f32> {
    (j + basis.0 * a + basis.1 * b).normalize()
}

/// Runs Gauss–Newton from `(j1, j2)`; returns the axes, final cost and iterations.
fn gauss_newton(
    pb: &Problem<'_>,
    params: &HingeParams,
    mut j1: Vector3<f32>,
    mut j2: Vector3<f32>,
    iterations: usize,
) -> (Vector3<f32>, Vector3<f32>, f32, usize) {
    let mut done = 0;
    let mut current = pb.cost(&j1, &j2).0;
    for _ in 0..iterations {
        done += 1;
        let ne = pb.normal_equations(&j1, &j2);
        // A little damping keeps the step defined when one axis is unobservable.
        let damp = 1e-6 * ne.h.trace().max(1e-12);
        let h = ne.h + Matrix4::identity() * damp;
        let Some(chol) = h.cholesky() else { break };
        let delta = -chol.solve(&ne.g);
        let (b1, b2) = (tangent_basis(&j1), tangent_basis(&j2));
        let mut step = 1.0;
        let mut accepted = false;
        for _ in 0..8 {
            let d = delta * step;
            let n1 = retract(&j1, &b1, d[0], d[1]);
            let n2 = retract(&j2, &b2, d[2], d[3]);
            let c = pb.cost(&n1, &n2).0;
            if c <= current {
                j1 = n1;
                j2 = n2;
                current = c;
                accepted = true;
                break;
            }
            step *= 0.5;
        }
        if !accepted || delta.norm() * step < params.tolerance_rad {
            break;
        }
    }
    (j1, j2, current, done)
}

/// Estimates the hinge axis in both sensor frames from rate pairs. See the module docs for
/// the method, the quality figures and the sign convention.
pub fn estimate_hinge_axes(
    pairs: &[GyroPair],
    params: &HingeParams,
) -> Result<HingeAxisFit, CalibError> {
    fit_hinge(pairs, params, cfg!(any(test, feature = "alloc")))
}

/// [`estimate_hinge_axes`]; `prepare`: collect the usable pairs once (needs a heap; ignored
/// without one), else filter the slice at every pass. The result is the same.
#[cfg_attr(not(any(test, feature = "alloc")), allow(unused_variables))]
fn fit_hinge(
    pairs: &[GyroPair],
    params: &HingeParams,
    prepare: bool,
) -> Result<HingeAxisFit, CalibError> {
    let mut pb = Problem {
        items: Items::Raw(pairs),
        min_rate: params.min_rate_rad_s,
        gravity_w: 0.0,
        gravity_tolerance: params.gravity_tolerance,
    };
    let (mut used, mut rate_sq) = (0usize, 0.0f32);
    pb.for_each(|(w1, w2, _)| {
        used += 1;
        rate_sq += 0.5 * (w1.norm_squared() + w2.norm_squared());
    });
    if used < params.min_samples.max(5) {
        return Err(CalibError::TooFewSamples {
            got: used,
            needed: params.min_samples.max(5),
        });
    }
    let rms_rate = libm::sqrtf(rate_sq / used as f32);
    if params.gravity_weight > 0.0 {
        pb.gravity_w = params.gravity_weight * rms_rate;
    }
    // With a heap, the usable pairs (and their unit specific forces) once, instead of at each
    // of the hundreds of passes below: the same values in the same order.
    #[cfg(any(test, feature = "alloc"))]
    let ready: alloc::vec::Vec<Usable> = if prepare {
        pairs.iter().filter_map(|p| pb.usable(p)).collect()
    } else {
        alloc::vec::Vec::new()
    };
    #[cfg(any(test, feature = "alloc"))]
    let pb = if prepare {
        Problem {
            items: Items::Ready(&ready),
            ..pb
        }
    } else {
        pb
    };
    let mut with_gravity = false;
    if pb.gravity_w > 0.0 {
        pb.for_each(|(_, _, g)| with_gravity |= g.is_some());
    }
    let axes = [Vector3::x(), Vector3::y(), Vector3::z()];
    // The gravity term tells the relative sign of j2: try both.
    let signs: &[f32] = if with_gravity { &[1.0, -1.0] } else { &[1.0] };
    let mut best: Option<(Vector3<f32>, Vector3<f32>, f32)> = None;
    for a in &axes {
        for b in &axes {
            for &sign in signs {
                let (j1, j2, c, _) =
                    gauss_newton(&pb, params, *a, *b * sign, params.start_iterations);
                if best.is_none_or(|(_, _, bc)| c < bc) {
                    best = Some((j1, j2, c));
                }
            }
        }
    }
    let Some((j1, j2, _)) = best else {
        return Err(CalibError::Degenerate);
    };
    let (mut j1, mut j2, final_cost, iterations) =
        gauss_newton(&pb, params, j1, j2, params.max_iterations);

    // j1 with its largest component positive (j2's sign is decided below).
    let imax = j1.iamax();
    if j1[imax] < 0.0 {
        j1 = -j1;
    }
    // Quality at the solution (the reported residual is the rates' alone).
    let ne = pb.normal_equations(&j1, &j2);
    let n = ne.n.max(1);
    let rms_residual = libm::sqrtf(pb.cost(&j1, &j2).1 / n as f32);
    let mut corr = [0.0f32; 3];
    pb.for_each(|(w1, w2, _)| {
        let (x, y) = (w1.dot(&j1), w2.dot(&j2));
        corr[0] += x * y;
        corr[1] += x * x;
        corr[2] += y * y;
    });
    let eig = ne.h.try_symmetric_eigen(f32::EPSILON, 200);
    let excitation_ratio = match eig {
        Some(e) => {
            let (mut lo, mut hi) = (f32::INFINITY, 0.0f32);
            for &v in e.eigenvalues.iter() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
            if hi > 0.0 { lo.max(0.0) / hi } else { 0.0 }
        }
        None => 0.0,
    };
    let dof = (ne.rows as f32 - 4.0).max(1.0);
    let sigma2 = final_cost / dof;
    let axis_sigma_rad = match ne.h.try_inverse() {
        Some(inv) if excitation_ratio > 1e-7 => [
            libm::sqrtf((sigma2 * (inv[(0, 0)] + inv[(1, 1)])).max(0.0)),
            libm::sqrtf((sigma2 * (inv[(2, 2)] + inv[(3, 3)])).max(0.0)),
        ],
        _ => [f32::INFINITY; 2],
    };

    // Sign of j2: the axial rates must correlate positively.
    let denom = libm::sqrtf(corr[1] * corr[2]);
    let mut sign_correlation = if denom > 0.0 { corr[0] / denom } else { 0.0 };
    if sign_correlation < 0.0 {
        j2 = -j2;
        sign_correlation = -sign_correlation;
    }
    // Gravity's say: for a hinge g₁·j₁ = g₂·j₂ (every pair with finite specific forces).
    let (mut sxy, mut sxx, mut syy) = (0.0f64, 0.0f64, 0.0f64);
    for p in pairs {
        let x = f64::from(Vector3::from(p.parent_acc_m_s2).dot(&j1));
        let y = f64::from(Vector3::from(p.child_acc_m_s2).dot(&j2));
        if x.is_finite() && y.is_finite() {
            sxy += x * y;
            sxx += x * x;
            syy += y * y;
        }
    }
    let mut gravity_sign_correlation = if sxx * syy > 0.0 {
        (sxy / libm::sqrt(sxx * syy)) as f32
    } else {
        0.0
    };
    if sign_correlation < 0.3 && gravity_sign_correlation < -0.5 {
        j2 = -j2;
        sign_correlation = -sign_correlation;
        gravity_sign_correlation = -gravity_sign_correlation;
    }
    let mut joint_sq = 0.0f32;
    pb.for_each(|(w1, w2, _)| {
        let r = w2.dot(&j2) - w1.dot(&j1);
        joint_sq += r * r;
    });
    let rms_joint_rate = libm::sqrtf(joint_sq / n as f32);
    let verdict = if rms_residual > params.max_relative_residual * rms_rate {
        HingeVerdict::PoorFit
    } else if excitation_ratio < params.min_excitation_ratio
        || axis_sigma_rad[0] > params.max_axis_sigma_rad
        || axis_sigma_rad[1] > params.max_axis_sigma_rad
        // (A NaN joint rate is no evidence of motion.)
        || rms_joint_rate.is_nan()
        || rms_joint_rate < params.min_joint_rate_rad_s
    {
        HingeVerdict::WeakExcitation
    } else {
        HingeVerdict::Reliable
    };
    Ok(HingeAxisFit {
        axis_parent: j1.into(),
        axis_child: j2.into(),
        rms_residual_rad_s: rms_residual,
        rms_rate_rad_s: rms_rate,
        rms_joint_rate_rad_s: rms_joint_rate,
        excitation_ratio,
        axis_sigma_rad,
        sign_correlation,
        gravity_sign_correlation,
        samples_used: ne.n,
        iterations,
        verdict,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pairs of a hinge about the parent's z with the child sensor at a fixed rotation, with
    /// the cases the filter drops mixed in: non-finite rates, rates below the gate, specific
    /// forces off 1 g (no gravity term) and missing ones.
    fn mixed_pairs() -> alloc::vec::Vec<GyroPair> {
        let mount = UnitQuaternion::from_euler_angles(0.4, -0.2, 0.9);
        let axis = Vector3::z_axis();
        (0..3000)
            .map(|k| {
                let t = k as f32 * 0.01;
                let w1 = Vector3::new(
                    0.6 * (0.7 * t).sin(),
                    0.5 * (1.1 * t).cos(),
                    0.3 * (0.4 * t).sin(),
                );
                let (theta, theta_dot) = (0.9 * (1.3 * t).sin(), 0.9 * 1.3 * (1.3 * t).cos());
                let r = UnitQuaternion::from_axis_angle(&axis, theta) * mount;
                let w2 = r.inverse() * (w1 + axis.into_inner() * theta_dot);
                let a1 = UnitQuaternion::from_euler_angles(0.3 * (0.5 * t).sin(), 0.2, 0.0)
                    .inverse()
                    * Vector3::new(0.0, 0.0, STANDARD_GRAVITY_M_S2);
                let a2 = r.inverse() * a1;
                let mut p = GyroPair::rates(w1.into(), w2.into()).with_acc(a1.into(), a2.into());
                match k % 11 {
                    0 => p.child_rad_s[1] = f32::NAN,
                    1 => {
                        p.parent_rad_s = [0.01, 0.0, 0.0];
                        p.child_rad_s = [0.0, 0.02, 0.0];
                    }
                    2 => p.parent_acc_m_s2 = [0.0, 0.0, 1.5 * STANDARD_GRAVITY_M_S2],
                    3 => p.child_acc_m_s2 = [f32::NAN; 3],
                    _ => {}
                }
                p
            })
            .collect()
    }

    /// The fit over the usable pairs prepared once (what builds with a heap run) is the fit
    /// that filters the slice at every pass (builds without one), to the bit.
    #[test]
    fn prepared_pairs_give_the_same_fit_as_the_filtered_slice() {
        let pairs = mixed_pairs();
        let params = HingeParams::default();
        let prepared = fit_hinge(&pairs, &params, true).expect("fit");
        let filtered = fit_hinge(&pairs, &params, false).expect("fit");
        assert_eq!(prepared, filtered);
        assert_eq!(prepared.verdict, HingeVerdict::Reliable, "{prepared:?}");
        let off = Vector3::from(prepared.axis_parent)
            .angle(&Vector3::z())
            .to_degrees();
        assert!(off < 0.5, "axis {off}° off: {prepared:?}");
        // Without the gravity term the two paths agree too.
        let rates_only = HingeParams {
            gravity_weight: 0.0,
            ..params
        };
        assert_eq!(
            fit_hinge(&pairs, &rates_only, true).expect("fit"),
            fit_hinge(&pairs, &rates_only, false).expect("fit")
        );
    }
}
