//! Magnetometer calibration from motion: hard iron (an offset) and soft iron (a 3×3 matrix).
//!
//! A magnetometer fixed to a body that carries magnetised or ferrous parts does not measure the
//! earth field `h` (constant in the world) but `m = D·h_s + b`, with `h_s` the field in the
//! sensor frame, `b` the hard-iron offset and `D` the soft-iron distortion (with scale errors
//! and cross-axis coupling). Turned through many orientations in a homogeneous field, the
//! readings therefore lie on an ellipsoid, not on a sphere about the origin. The correction is
//!
//! ```text
//! m' = W·(m − b)        ‖m'‖ = F for every orientation
//! ```
//!
//! with `W` symmetric (the correction that rotates the sensor frame least; `D` itself is only
//! observable up to a rotation) and `F` the geometric mean of the ellipsoid's semi-axes, so that
//! the corrected field keeps the magnetometer's unit (µT, or a device's normalised unit).
//!
//! [`MagCalibrator`] accumulates what the 10×10 scatter matrix of the quadric's design vector
//! `[x², y², z², 2yz, 2xz, 2xy, 2x, 2y, 2z, 1]` needs: the sums of the 35 monomials of degree
//! ≤ 4 of the readings (streaming, `f64`, no heap, 296 bytes; on a Cortex-M4F 7 766
//! instructions per reading, `BENCHMARKS.md`), so a firmware can calibrate on the device.
//! [`MagCalibrator::fit`] then solves, by linear least squares on the algebraic distance:
//! - [`MagModel::HardIron`]: a sphere (`W = I`, 4 parameters). Needs the orientations to span
//!   a cap of the sphere of directions ([`MagCriteria::min_spread_hard`]).
//! - [`MagModel::HardAndSoftIron`]: a general ellipsoid (9 parameters, constraint
//!   `tr M = 1`, which is rotation invariant). Needs a richer motion
//!   ([`MagCriteria::min_spread_soft`]: about a hemisphere of directions or more).
//! - [`MagModel::Auto`]: the ellipsoid when the motion supports it, else the sphere.
//!
//! The fit refuses ([`CalibError`]) rather than return what the data cannot support: too few
//! samples, a motion that leaves a direction unexcited (`spread = √(3·λ_min) / R`, with
//! `λ_min` the smallest eigenvalue of the readings' covariance and `R` the radius of the sphere
//! fit: 1 for readings spread evenly over the whole sphere, 0.5 over a hemisphere, 0 for a turn
//! about one axis), an offset the readings do not determine (its standard deviation from the
//! sphere fit's residuals beyond [`MagCriteria::max_offset_sd_rel`] of the field: a sensor that
//! hardly turned gives a small cloud through which many spheres fit), a quadric that is not an
//! ellipsoid, one whose axes differ by more than [`MagCriteria::max_axis_ratio`] (no plausible
//! soft iron), or a corrected magnitude that still varies by more than
//! [`MagCriteria::max_residual_rel`] (an inhomogeneous or disturbed field). None of these
//! depends on the size of the offset: hard iron many times the earth field is calibrated as well.
//! [`MagFit`] reports the relative RMS spread of the field magnitude before and after the
//! correction, computed from the same sums.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

use super::CalibError;

/// Which magnetometer error model to fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MagModel {
    /// Offset only (sphere fit).
    HardIron,
    /// Offset and symmetric 3×3 correction (ellipsoid fit).
    HardAndSoftIron,
    /// [`HardAndSoftIron`](Self::HardAndSoftIron) when the motion's spread reaches
    /// [`MagCriteria::min_spread_soft`] and the ellipsoid is plausible, else
    /// [`HardIron`](Self::HardIron).
    Auto,
}

/// When a fit is accepted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagCriteria {
    /// Fewest samples.
    pub min_samples: u32,
    /// Largest standard deviation of the fitted offset (its least-determined component, from
    /// the sphere fit's residuals), relative to the field magnitude.
    pub max_offset_sd_rel: f32,
    /// At most this many readings count as independent in that standard deviation
    /// (consecutive readings share the field's disturbances, so their errors do not average
    /// out as white noise would).
    pub independent_samples: u32,
    /// Smallest spread of the readings for the sphere fit.
    pub min_spread_hard: f32,
    /// Smallest spread of the readings for the ellipsoid fit.
    pub min_spread_soft: f32,
    /// Largest ratio of the ellipsoid's longest to shortest semi-axis.
    pub max_axis_ratio: f32,
    /// Largest relative RMS spread of the corrected field magnitude: beyond it the field was
    /// not homogeneous where the sensor turned, or the readings were disturbed.
    pub max_residual_rel: f32,
}

impl Default for MagCriteria {
    /// 100 samples; offset standard deviation 1 % of the field (2 000 independent readings);
    /// spread 0.25 (sphere: e.g. a sensor tilted up to 40° at every heading, with the field's
    /// dip of 66°) and 0.45 (ellipsoid: about a hemisphere); semi-axes within a factor of 1.5;
    /// corrected magnitude within 8 % RMS. Measured on the BROAD trials: the accepted ones
    /// have offset standard deviations of 0.13–0.38 %, the one whose sensor hardly turns 3.0 %.
    fn default() -> Self {
        Self {
            min_samples: 100,
            max_offset_sd_rel: 0.01,
            independent_samples: 2000,
            min_spread_hard: 0.25,
            min_spread_soft: 0.45,
            max_axis_ratio: 1.5,
            max_residual_rel: 0.08,
        }
    }
}

/// A fitted magnetometer calibration, in the magnetometer's own unit and sensor frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagFit {
    /// The model that was fitted ([`MagModel::HardIron`] or [`MagModel::HardAndSoftIron`]).
    pub model: MagModel,
    /// Hard-iron offset `b`, subtracted first.
    pub hard_iron: [f32; 3],
    /// Soft-iron correction `W` (row-major, symmetric; identity for the sphere fit).
    pub soft_iron: [[f32; 3]; 3],
    /// Corrected field magnitude `F` (the sphere's radius, or the ellipsoid's geometric mean
    /// semi-axis).
    pub field_norm: f32,
    /// Relative RMS deviation of `‖m‖` from its mean over the samples, before the correction.
    pub residual_rel_before: f32,
    /// Relative RMS deviation of `‖W·(m − b)‖` from `F`, after it.
    pub residual_rel: f32,
    /// Spread of the readings (see the module docs).
    pub spread: f32,
    /// Standard deviation of the offset's least-determined component, relative to the field.
    pub offset_sd_rel: f32,
    /// Samples in the fit.
    pub samples: u32,
}

impl MagFit {
    /// The corrected reading `W·(m − b)`.
    pub fn apply(&self, m: [f32; 3]) -> [f32; 3] {
        apply(&self.hard_iron, &self.soft_iron, m)
    }

    /// `‖W·(m − b)‖ / F − 1`: how far one reading is from the fitted field magnitude (e.g. to
    /// drop readings taken near a magnet and fit again).
    pub fn relative_error(&self, m: [f32; 3]) -> f32 {
        let c = self.apply(m);
        libm::sqrtf(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]) / self.field_norm - 1.0
    }
}

/// [`MagCalibrator::fit`] twice over `readings`: the first fit (whose residual is not judged)
/// finds the readings beyond three times its relative residual (at least 1 %), e.g. those taken
/// near a magnet, and the second fits the rest with `criteria`. Returns the second fit (its
/// `samples` are the readings kept), or [`CalibError::Inconsistent`] when it would keep fewer
/// than four readings in five.
pub fn fit_trimmed(
    readings: &[[f32; 3]],
    model: MagModel,
    criteria: &MagCriteria,
) -> Result<MagFit, CalibError> {
    let fit_of = |keep: &dyn Fn(&[f32; 3]) -> bool, criteria: &MagCriteria| {
        let mut c = MagCalibrator::new();
        for m in readings.iter().filter(|m| keep(m)) {
            c.push(*m);
        }
        c.fit(model, criteria)
    };
    let lenient = MagCriteria {
        max_residual_rel: f32::INFINITY,
        max_offset_sd_rel: f32::INFINITY,
        ..*criteria
    };
    let first = fit_of(&|_| true, &lenient)?;
    let limit = (3.0 * first.residual_rel).max(0.01);
    let second = fit_of(&|m| f32::abs(first.relative_error(*m)) <= limit, criteria)?;
    // Dropping more than a fifth: no single field explains the readings.
    if u64::from(second.samples) * 5 < u64::from(first.samples) * 4 {
        return Err(CalibError::Inconsistent {
            kept: second.samples as usize,
            of: first.samples as usize,
        });
    }
    Ok(second)
}

/// `W·(m − b)` (what the pipeline applies with a calibration's magnetometer fields).
#[inline]
pub fn apply(hard_iron: &[f32; 3], soft_iron: &[[f32; 3]; 3], m: [f32; 3]) -> [f32; 3] {
    let d = [
        m[0] - hard_iron[0],
        m[1] - hard_iron[1],
        m[2] - hard_iron[2],
    ];
    core::array::from_fn(|r| {
        soft_iron[r][0] * d[0] + soft_iron[r][1] * d[1] + soft_iron[r][2] * d[2]
    })
}

type M10 = SMatrix<f64, 10, 10>;
type V10 = SVector<f64, 10>;

/// Monomials `xᵃ·yᵇ·zᶜ` of degree 0 to 4 (35 of them, by degree): every entry of the design
/// vector's scatter matrix is a multiple of one of their sums.
const MONOMIALS: usize = 35;

/// Exponents of monomial `k`, in [`MONOMIALS`] order.
const fn exponents() -> [[u8; 3]; MONOMIALS] {
    let mut e = [[0u8; 3]; MONOMIALS];
    let mut k = 0;
    let mut deg = 0u8;
    while deg <= 4 {
        let mut a = deg as i32;
        while a >= 0 {
            let mut b = deg as i32 - a;
            while b >= 0 {
                e[k] = [a as u8, b as u8, (deg as i32 - a - b) as u8];
                k += 1;
                b -= 1;
            }
            a -= 1;
        }
        deg += 1;
    }
    e
}

const EXPONENTS: [[u8; 3]; MONOMIALS] = exponents();

const fn index_of(e: [u8; 3]) -> usize {
    let mut k = 0;
    while k < MONOMIALS {
        if EXPONENTS[k][0] == e[0] && EXPONENTS[k][1] == e[1] && EXPONENTS[k][2] == e[2] {
            return k;
        }
        k += 1;
    }
    usize::MAX
}

/// For monomial `k ≥ 1`: the monomial of one degree less and the variable (0 x, 1 y, 2 z) that
/// multiply to it, so one reading's monomials cost 34 multiplications.
const fn parents() -> [(u8, u8); MONOMIALS] {
    let mut p = [(0u8, 0u8); MONOMIALS];
    let mut k = 1;
    while k < MONOMIALS {
        let e = EXPONENTS[k];
        let var = if e[0] > 0 {
            0
        } else if e[1] > 0 {
            1
        } else {
            2
        };
        let mut lower = e;
        lower[var] -= 1;
        p[k] = (index_of(lower) as u8, var as u8);
        k += 1;
    }
    p
}

const PARENTS: [(u8, u8); MONOMIALS] = parents();

/// The design vector `[x², y², z², 2yz, 2xz, 2xy, 2x, 2y, 2z, 1]`: exponents and factors.
const DESIGN: [([u8; 3], f64); 10] = [
    ([2, 0, 0], 1.0),
    ([0, 2, 0], 1.0),
    ([0, 0, 2], 1.0),
    ([0, 1, 1], 2.0),
    ([1, 0, 1], 2.0),
    ([1, 1, 0], 2.0),
    ([1, 0, 0], 2.0),
    ([0, 1, 0], 2.0),
    ([0, 0, 1], 2.0),
    ([0, 0, 0], 1.0),
];

/// Streaming sums for [`MagCalibrator::fit`]: the sums of the 35 monomials of degree ≤ 4 of
/// the scaled readings (296 bytes, `f64`).
#[derive(Debug, Clone, PartialEq)]
pub struct MagCalibrator {
    sums: [f64; MONOMIALS],
    n: u32,
    /// Readings are multiplied by this (one over the first reading's magnitude) before they are
    /// summed, so the sums stay near 1 whatever the unit.
    inv_scale: f64,
}

impl Default for MagCalibrator {
    fn default() -> Self {
        Self::new()
    }
}

impl MagCalibrator {
    /// Empty sums.
    pub const fn new() -> Self {
        Self {
            sums: [0.0; MONOMIALS],
            n: 0,
            inv_scale: 0.0,
        }
    }

    /// Samples summed so far.
    pub const fn samples(&self) -> u32 {
        self.n
    }

    /// Adds one reading (any unit, sensor frame). Readings with a non-finite component, and a
    /// zero first reading, are skipped; returns whether this one counted.
    pub fn push(&mut self, m: [f32; 3]) -> bool {
        if !m.iter().all(|v| v.is_finite()) {
            return false;
        }
        let m = m.map(f64::from);
        if self.n == 0 {
            let norm = libm::sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2]);
            if norm <= 0.0 {
                return false;
            }
            self.inv_scale = 1.0 / norm;
        }
        let v = m.map(|c| c * self.inv_scale);
        let mut mono = [1.0f64; MONOMIALS];
        self.sums[0] += 1.0;
        for k in 1..MONOMIALS {
            let (parent, var) = PARENTS[k];
            mono[k] = mono[parent as usize] * v[var as usize];
            self.sums[k] += mono[k];
        }
        self.n += 1;
        true
    }

    /// `Σ d·dᵀ` from the monomial sums.
    fn scatter(&self) -> M10 {
        M10::from_fn(|r, c| {
            let (er, fr) = DESIGN[r];
            let (ec, fc) = DESIGN[c];
            let e = [er[0] + ec[0], er[1] + ec[1], er[2] + ec[2]];
            fr * fc * self.sums[index_of(e)]
        })
    }

    /// Fits `model` to the readings summed so far.
    pub fn fit(&self, model: MagModel, criteria: &MagCriteria) -> Result<MagFit, CalibError> {
        if self.n < criteria.min_samples.max(10) {
            return Err(CalibError::TooFewSamples {
                got: self.n as usize,
                needed: criteria.min_samples.max(10) as usize,
            });
        }
        let s = self.scatter();
        let n = f64::from(self.n);
        // Mean and covariance of the (scaled) readings: the `2x, 2y, 2z, 1` block.
        let mean = Vector3::new(s[(6, 9)], s[(7, 9)], s[(8, 9)]) / (2.0 * n);
        let second = Matrix3::from_fn(|r, c| s[(6 + r, 6 + c)] / (4.0 * n));
        let cov = second - mean * mean.transpose();
        let lmin = cov.symmetric_eigenvalues().min().max(0.0);
        let mean_sq = (s[(0, 9)] + s[(1, 9)] + s[(2, 9)]) / n;
        let (centre_sphere, r_sphere, centre_sd_rel) =
            fit_sphere(&s, n, f64::from(criteria.independent_samples))?;
        // Coverage of the fitted sphere in the least-excited direction.
        let spread_f = libm::sqrt(3.0 * lmin / (r_sphere * r_sphere)) as f32;
        if spread_f < criteria.min_spread_hard {
            return Err(CalibError::NotExcited {
                ratio: spread_f,
                min_ratio: criteria.min_spread_hard,
            });
        }
        // A sensor that hardly turned gives a small cloud of readings, through which many
        // spheres fit about as well: the offset is then uncertain.
        let offset_sd_rel = centre_sd_rel as f32;
        if offset_sd_rel > criteria.max_offset_sd_rel {
            return Err(CalibError::OutOfRange {
                quantity: "uncertainty of the offset (relative to the field)",
                value: offset_sd_rel,
                limit: criteria.max_offset_sd_rel,
            });
        }
        // Before: q0 = |u|²/mean|u|² − 1.
        let mut v0 = V10::zeros();
        for i in 0..3 {
            v0[i] = 1.0 / mean_sq;
        }
        v0[9] = -1.0;
        let before = residual_rel(&s, &v0, n);

        let want_soft = match model {
            MagModel::HardIron => false,
            MagModel::HardAndSoftIron => {
                if spread_f < criteria.min_spread_soft {
                    return Err(CalibError::NotExcited {
                        ratio: spread_f,
                        min_ratio: criteria.min_spread_soft,
                    });
                }
                true
            }
            MagModel::Auto => spread_f >= criteria.min_spread_soft,
        };
        let sphere = (
            MagModel::HardIron,
            centre_sphere,
            Matrix3::identity(),
            r_sphere,
        );
        let (fitted, b, w, f) = if want_soft {
            match fit_ellipsoid(&s, criteria.max_axis_ratio) {
                Ok((b, w, f)) => (MagModel::HardAndSoftIron, b, w, f),
                Err(e) if model == MagModel::HardAndSoftIron => return Err(e),
                Err(_) => sphere,
            }
        } else {
            sphere
        };
        // After: q = (u − b)ᵀ A (u − b) − 1 with A = WᵀW / F².
        let a = w.transpose() * w / (f * f);
        let ab = a * b;
        let mut v1 = V10::zeros();
        v1[0] = a[(0, 0)];
        v1[1] = a[(1, 1)];
        v1[2] = a[(2, 2)];
        v1[3] = a[(1, 2)];
        v1[4] = a[(0, 2)];
        v1[5] = a[(0, 1)];
        v1[6] = -ab.x;
        v1[7] = -ab.y;
        v1[8] = -ab.z;
        v1[9] = b.dot(&ab) - 1.0;
        let after = residual_rel(&s, &v1, n);
        if after > f64::from(criteria.max_residual_rel) {
            return Err(CalibError::OutOfRange {
                quantity: "relative spread of the corrected field magnitude",
                value: after as f32,
                limit: criteria.max_residual_rel,
            });
        }
        let bs = b / self.inv_scale;
        Ok(MagFit {
            model: fitted,
            hard_iron: [bs.x as f32, bs.y as f32, bs.z as f32],
            soft_iron: core::array::from_fn(|r| core::array::from_fn(|c| w[(r, c)] as f32)),
            field_norm: (f / self.inv_scale) as f32,
            residual_rel_before: before as f32,
            residual_rel: after as f32,
            spread: spread_f,
            offset_sd_rel,
            samples: self.n,
        })
    }
}

/// RMS of the quadric `dᵀv` over the samples, halved: for `v` normalised so that the quadric is
/// `‖c‖²/F² − 1`, this is the relative RMS deviation of `‖c‖` from `F` (to first order).
fn residual_rel(s: &M10, v: &V10, n: f64) -> f64 {
    let q2 = (v.transpose() * s * v)[(0, 0)].max(0.0);
    0.5 * libm::sqrt(q2 / n)
}

/// Sphere `|u|² + 2nᵀu + k = 0` by least squares over `n` samples: `(centre, radius, standard
/// deviation of the centre's least-determined component over the radius)`.
fn fit_sphere(s: &M10, n: f64, independent: f64) -> Result<(Vector3<f64>, f64, f64), CalibError> {
    // Design vector [|u|², 2x, 2y, 2z, 1] = T·d: its scatter is T·S·Tᵀ.
    let t = |r: usize, c: usize| -> f64 {
        match r {
            0 => f64::from(u8::from(c < 3)),
            _ => f64::from(u8::from(c == r + 5)),
        }
    };
    let tm = SMatrix::<f64, 5, 10>::from_fn(t);
    let ss = tm * s * tm.transpose();
    let g = SVector::<f64, 4>::from_fn(|i, _| ss[(i + 1, 0)]);
    let gm = SMatrix::<f64, 4, 4>::from_fn(|r, c| ss[(r + 1, c + 1)]);
    let chol = gm.cholesky().ok_or(CalibError::Degenerate)?;
    let w = -chol.solve(&g);
    let centre = -Vector3::new(w[0], w[1], w[2]);
    let r2 = centre.norm_squared() - w[3];
    if !(r2 > 0.0 && r2.is_finite()) {
        return Err(CalibError::Degenerate);
    }
    let r = libm::sqrt(r2);
    // Standard deviation of the centre: residual variance × (AᵀA)⁻¹, with at most
    // `independent` samples counted.
    let ssr = (ss[(0, 0)] + 2.0 * g.dot(&w) + (w.transpose() * gm * w)[(0, 0)]).max(0.0);
    let sigma2 = ssr / (n - 4.0).max(1.0) * (n / independent.min(n).max(1.0));
    let inv = chol.inverse();
    let var_max = (0..3).map(|i| inv[(i, i)]).fold(0.0f64, f64::max) * sigma2;
    Ok((centre, r, libm::sqrt(var_max) / r))
}

/// Ellipsoid by least squares with `tr M = 1`: `(centre, W, F)`.
fn fit_ellipsoid(
    s: &M10,
    max_axis_ratio: f32,
) -> Result<(Vector3<f64>, Matrix3<f64>, f64), CalibError> {
    let chol = s.cholesky().ok_or(CalibError::Degenerate)?;
    let mut c = V10::zeros();
    c[0] = 1.0;
    c[1] = 1.0;
    c[2] = 1.0;
    let y = chol.solve(&c);
    let denom = c.dot(&y);
    if !(denom > 0.0 && denom.is_finite()) {
        return Err(CalibError::Degenerate);
    }
    let v = y / denom;
    let m = Matrix3::new(v[0], v[5], v[4], v[5], v[1], v[3], v[4], v[3], v[2]);
    let n = Vector3::new(v[6], v[7], v[8]);
    let m_inv = m.try_inverse().ok_or(CalibError::Degenerate)?;
    let centre = -(m_inv * n);
    let k = centre.dot(&(m * centre)) - v[9];
    if !(k > 0.0 && k.is_finite()) {
        return Err(CalibError::Degenerate);
    }
    let eig = (m / k).symmetric_eigen();
    let (lmin, lmax) = (eig.eigenvalues.min(), eig.eigenvalues.max());
    if lmin <= 0.0 {
        // A hyperboloid or a cylinder: not a field turned through orientations.
        return Err(CalibError::Degenerate);
    }
    // Semi-axes r = 1/√λ.
    let ratio = libm::sqrt(lmax / lmin);
    if ratio > f64::from(max_axis_ratio) {
        return Err(CalibError::OutOfRange {
            quantity: "ellipsoid axis ratio",
            value: ratio as f32,
            limit: max_axis_ratio,
        });
    }
    let f = libm::pow(eig.eigenvalues.iter().product::<f64>(), -1.0 / 6.0);
    let sqrt_l = eig.eigenvalues.map(libm::sqrt);
    let w = eig.eigenvectors * Matrix3::from_diagonal(&sqrt_l) * eig.eigenvectors.transpose() * f;
    Ok((centre, w, f))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    /// Deterministic pseudo-random numbers in [0, 1).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f32 {
            self.0 = self
                .0
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((self.0 >> 40) as f32) / (1u64 << 24) as f32
        }
        fn gauss(&mut self) -> f32 {
            // Sum of 12 uniforms − 6: unit variance.
            (0..12).map(|_| self.next()).sum::<f32>() - 6.0
        }
    }

    /// Readings of a 50 µT field at orientations spread over `max_tilt_rad` from upright (all
    /// headings), through distortion `d` and offset `b`, with noise `sd`.
    fn readings(
        d: Matrix3<f32>,
        b: Vector3<f32>,
        max_tilt_rad: f32,
        sd: f32,
        count: usize,
    ) -> Vec<[f32; 3]> {
        let h = Vector3::new(20.0f32, 0.0, -45.8); // |h| = 50, dip 66°
        let mut rng = Lcg(7);
        (0..count)
            .map(|_| {
                let yaw = rng.next() * core::f32::consts::TAU;
                // Uniform over the cap: cos(tilt) uniform in [cos max, 1].
                let cmax = libm::cosf(max_tilt_rad);
                let ct = cmax + (1.0 - cmax) * rng.next();
                let tilt = libm::acosf(ct);
                let az = rng.next() * core::f32::consts::TAU;
                let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
                    * UnitQuaternion::from_axis_angle(
                        &nalgebra::Unit::new_normalize(Vector3::new(
                            libm::cosf(az),
                            libm::sinf(az),
                            0.0,
                        )),
                        tilt,
                    );
                // Sensor → world q: the field in the sensor frame is q⁻¹·h.
                let hs = q.inverse() * h;
                let m = d * hs + b + Vector3::new(rng.gauss(), rng.gauss(), rng.gauss()) * sd;
                [m.x, m.y, m.z]
            })
            .collect()
    }

    fn calibrator(r: &[[f32; 3]]) -> MagCalibrator {
        let mut c = MagCalibrator::new();
        for m in r {
            c.push(*m);
        }
        c
    }

    fn distortion() -> Matrix3<f32> {
        // Symmetric scale and coupling: axes 1.12 / 0.95 / 1.0 with 4 % coupling.
        Matrix3::new(1.12, 0.04, -0.03, 0.04, 0.95, 0.02, -0.03, 0.02, 1.0)
    }

    #[test]
    fn ellipsoid_fit_recovers_offset_and_makes_the_magnitude_constant() {
        let b = Vector3::new(12.0f32, -7.5, 30.0);
        let r = readings(distortion(), b, core::f32::consts::PI, 0.3, 4000);
        let fit = calibrator(&r)
            .fit(MagModel::Auto, &MagCriteria::default())
            .unwrap();
        assert_eq!(fit.model, MagModel::HardAndSoftIron);
        for i in 0..3 {
            assert!((fit.hard_iron[i] - b[i]).abs() < 0.2, "{fit:?}");
        }
        // W·D is a rotation times F/50 (symmetric W: a pure scale here, D is symmetric).
        let w = Matrix3::from_fn(|r, c| fit.soft_iron[r][c]);
        let wd = w * distortion() * (50.0 / fit.field_norm);
        assert!((wd - Matrix3::identity()).norm() < 0.01, "{wd}");
        assert!(fit.residual_rel_before > 0.05, "{fit:?}");
        // Noise 0.3 µT on 50 µT: 0.6 % per axis → about 0.35 % in the magnitude.
        assert!(fit.residual_rel < 0.006, "{fit:?}");
        for m in &r[..50] {
            assert!(fit.relative_error(*m).abs() < 0.03);
        }
        assert!(fit.spread > 0.8, "{fit:?}");
    }

    #[test]
    fn sphere_fit_on_a_cap_and_refusals() {
        let b = Vector3::new(-4.0f32, 2.0, 6.0);
        // Upright ± 40° at every heading: a spread between the two thresholds → the sphere.
        let r = readings(Matrix3::identity(), b, 0.7, 0.2, 3000);
        let c = calibrator(&r);
        let fit = c.fit(MagModel::Auto, &MagCriteria::default()).unwrap();
        assert_eq!(fit.model, MagModel::HardIron, "{fit:?}");
        assert!(fit.spread > 0.25 && fit.spread < 0.45, "{fit:?}");
        assert_eq!(
            fit.soft_iron,
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
        );
        for i in 0..3 {
            assert!((fit.hard_iron[i] - b[i]).abs() < 0.5, "{fit:?}");
        }
        assert!((fit.field_norm - 50.0).abs() < 0.5, "{fit:?}");
        assert!(matches!(
            c.fit(MagModel::HardAndSoftIron, &MagCriteria::default()),
            Err(CalibError::NotExcited { .. })
        ));
        // Turning about the vertical only: one direction unexcited.
        let flat = readings(Matrix3::identity(), b, 0.0, 0.2, 3000);
        assert!(matches!(
            calibrator(&flat).fit(MagModel::HardIron, &MagCriteria::default()),
            Err(CalibError::NotExcited { .. })
        ));
        assert!(matches!(
            calibrator(&r[..50]).fit(MagModel::HardIron, &MagCriteria::default()),
            Err(CalibError::TooFewSamples { got: 50, .. })
        ));
        // A sensor that hardly turned (±3°): its readings are a small cloud, whatever its shape.
        let cloud = readings(Matrix3::identity(), b, 0.05, 1.0, 3000);
        assert!(matches!(
            calibrator(&cloud).fit(MagModel::HardIron, &MagCriteria::default()),
            Err(CalibError::NotExcited { .. })
        ));
        // A disturbed field: every fifth reading 30 % off.
        let disturbed: Vec<[f32; 3]> = readings(Matrix3::identity(), b, 3.0, 0.2, 3000)
            .iter()
            .enumerate()
            .map(|(k, m)| if k % 5 == 0 { m.map(|v| v * 1.3) } else { *m })
            .collect();
        assert!(matches!(
            calibrator(&disturbed).fit(MagModel::Auto, &MagCriteria::default()),
            Err(CalibError::OutOfRange { .. })
        ));
    }

    #[test]
    fn calibrated_sensor_stays_calibrated_and_nan_is_skipped() {
        let r = readings(
            Matrix3::identity(),
            Vector3::zeros(),
            core::f32::consts::PI,
            0.3,
            3000,
        );
        let mut c = calibrator(&r);
        assert!(!c.push([f32::NAN, 1.0, 2.0]));
        assert_eq!(c.samples(), 3000);
        let fit = c
            .fit(MagModel::HardAndSoftIron, &MagCriteria::default())
            .unwrap();
        for i in 0..3 {
            assert!(fit.hard_iron[i].abs() < 0.1, "{fit:?}");
            for j in 0..3 {
                let id = if i == j { 1.0 } else { 0.0 };
                assert!((fit.soft_iron[i][j] - id).abs() < 0.01, "{fit:?}");
            }
        }
        assert!(
            (fit.residual_rel - fit.residual_rel_before).abs() < 0.002,
            "{fit:?}"
        );
    }

    #[test]
    fn implausible_soft_iron_is_refused_or_falls_back() {
        let d = Matrix3::from_diagonal(&Vector3::new(2.0f32, 1.0, 1.0));
        let r = readings(
            d,
            Vector3::new(1.0, 2.0, 3.0),
            core::f32::consts::PI,
            0.2,
            3000,
        );
        let c = calibrator(&r);
        assert!(matches!(
            c.fit(MagModel::HardAndSoftIron, &MagCriteria::default()),
            Err(CalibError::OutOfRange { .. })
        ));
        // The sphere it falls back to leaves the magnitude varying by 22 %: refused as well.
        assert!(matches!(
            c.fit(MagModel::Auto, &MagCriteria::default()),
            Err(CalibError::OutOfRange { .. })
        ));
    }

    #[test]
    fn trimmed_fit_drops_readings_near_a_magnet() {
        let b = Vector3::new(3.0f32, -2.0, 1.0);
        // Every 20th reading 40 % too strong: the plain fit's magnitude spread is beyond 8 %.
        let r: Vec<[f32; 3]> = readings(distortion(), b, 3.0, 0.2, 4000)
            .iter()
            .enumerate()
            .map(|(k, m)| {
                if k % 20 == 0 {
                    core::array::from_fn(|i| (m[i] - b[i]) * 1.4 + b[i])
                } else {
                    *m
                }
            })
            .collect();
        let criteria = MagCriteria::default();
        assert!(matches!(
            calibrator(&r).fit(MagModel::Auto, &criteria),
            Err(CalibError::OutOfRange { .. })
        ));
        let fit = fit_trimmed(&r, MagModel::Auto, &criteria).unwrap();
        assert_eq!(fit.samples, 3800, "{fit:?}");
        for i in 0..3 {
            assert!((fit.hard_iron[i] - b[i]).abs() < 0.3, "{fit:?}");
        }
    }

    #[test]
    fn monomial_sums_give_the_design_vectors_scatter() {
        let r = readings(distortion(), Vector3::new(5.0, -3.0, 8.0), 3.0, 0.5, 200);
        let c = calibrator(&r);
        let mut direct = M10::zeros();
        for m in &r {
            let [x, y, z] = m.map(|v| f64::from(v) * c.inv_scale);
            let d = V10::from_column_slice(&[
                x * x,
                y * y,
                z * z,
                2.0 * y * z,
                2.0 * x * z,
                2.0 * x * y,
                2.0 * x,
                2.0 * y,
                2.0 * z,
                1.0,
            ]);
            direct += d * d.transpose();
        }
        let s = c.scatter();
        assert!((s - direct).norm() < 1e-9 * direct.norm(), "{}", s - direct);
        assert_eq!(EXPONENTS[MONOMIALS - 1], [0, 0, 4]);
    }

    #[test]
    fn unit_does_not_matter() {
        let b = Vector3::new(0.3f32, 0.1, -0.2);
        let r: Vec<[f32; 3]> = readings(distortion(), b * 50.0, core::f32::consts::PI, 0.3, 2000)
            .iter()
            .map(|m| m.map(|v| v / 50.0))
            .collect();
        let fit = calibrator(&r)
            .fit(MagModel::Auto, &MagCriteria::default())
            .unwrap();
        for i in 0..3 {
            assert!((fit.hard_iron[i] - b[i]).abs() < 0.005, "{fit:?}");
        }
    }
}
