//! The thesis's per-axis linear Kalman filters (SEED §3) and the bias-tracking gyro filter the
//! thesis names as future work.
//!
//! All filters are scalar-measurement discrete KFs (Welch & Bishop): predict
//! `x⁻ = A x`, `P⁻ = A P Aᵀ + Q`; update `K = P⁻Hᵀ / (H P⁻ Hᵀ + R)`, `x = x⁻ + K (z − H x⁻)`,
//! with the covariance update in **Joseph form** `P = (I − KH) P⁻ (I − KH)ᵀ + K R Kᵀ`,
//! every covariance product computed on the upper triangle and mirrored, so `P` is
//! exactly symmetric and stays positive semi-definite in `f32` (checked over 10⁷ steps).
//! `A` and `Q` are recomputed from each step's `dt_s`, so irregular sampling is handled.
//! A non-positive or non-finite `dt_s` is treated as 0 (no propagation); a non-finite
//! measurement is skipped (predict only), so bad input never corrupts the state.
//!
//! Each filter works on one axis of one sensor in the sensor frame:
//! - [`AccKf`]: state `[p (m), v (m/s), a (m/s²)]`, `A` constant acceleration, `H = [0, 0, 1]`,
//!   measurement = specific force minus the at-rest mean (gravity removal valid only without
//!   rotation). Position and velocity are unobservable from acceleration alone: their
//!   variances grow without bound (the thesis's observed drift is structural).
//! - [`GyroKf`]: state `[θ (rad), ω (rad/s)]`, `A = [[1, Δt], [0, 1]]`, `H = [0, 1]`,
//!   measurement = median-filtered rate minus bias.
//! - [`GyroBiasKf`]: state `[θ (rad), ω (rad/s), b (rad/s)]` with the bias a random walk;
//!   measurement `z = ω + b` (the rate before bias removal, or after removing a prior bias),
//!   plus a pseudo-measurement `ω = 0` whenever rest is detected, which makes `b` observable.
//!
//! `P0 = 0` is the thesis's choice and the default; it claims a perfectly known start state,
//! so the gain starts at 0 and grows only as `Q` accumulates (slow start-up). Set `p0` to a
//! realistic diagonal for a faster start.

// Per-axis arithmetic over several parallel arrays reads best with an index.
#![allow(clippy::needless_range_loop)]

use crate::types::positive_finite;

/// Which process-noise matrix `Q` to build from `q` and `Δt` (SEED §3: the thesis text cannot
/// settle which form it used, so both are offered).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ProcessNoise {
    /// Continuous white noise on the highest derivative, integrated over `Δt` (Li & Jilkov):
    /// `q` is a power spectral density (see each filter for its unit).
    #[default]
    Continuous,
    /// Discrete Wiener sequence: the highest derivative changes by an independent random
    /// increment each step, `Q = q·ΓΓᵀ`; `q` is that increment's variance per step.
    DiscreteWiener,
}

/// An `N × N` matrix as rows.
pub type Mat<const N: usize> = [[f32; N]; N];

/// A linear KF with `N` states and a scalar measurement (the shared numerics). Plain arrays
/// and fixed loops, so the cost is the same at every optimisation level.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScalarKf<const N: usize> {
    /// State estimate.
    pub x: [f32; N],
    /// Error covariance (symmetric positive semi-definite), rows.
    pub p: Mat<N>,
}

impl<const N: usize> ScalarKf<N> {
    /// State 0 and covariance `diag(p0)` (non-finite or negative entries become 0).
    pub fn new(p0: [f32; N]) -> Self {
        let mut p = [[0.0; N]; N];
        for i in 0..N {
            p[i][i] = if positive_finite(p0[i]) { p0[i] } else { 0.0 };
        }
        Self { x: [0.0; N], p }
    }

    /// Predict with transition `a` and process noise `q`: `x = A x`, `P = A P Aᵀ + Q`.
    /// Returns `false` (state unchanged) if the result would not be finite.
    pub fn predict(&mut self, a: &Mat<N>, q: &Mat<N>) -> bool {
        let mut x = [0.0; N];
        for i in 0..N {
            for j in 0..N {
                x[i] += a[i][j] * self.x[j];
            }
        }
        // AP
        let mut ap = [[0.0; N]; N];
        for i in 0..N {
            for k in 0..N {
                let aik = a[i][k];
                if aik != 0.0 {
                    for j in 0..N {
                        ap[i][j] += aik * self.p[k][j];
                    }
                }
            }
        }
        // (AP)Aᵀ + Q, upper triangle then mirrored.
        let mut p = [[0.0; N]; N];
        for i in 0..N {
            for j in i..N {
                let mut acc = q[i][j];
                for k in 0..N {
                    acc += ap[i][k] * a[j][k];
                }
                p[i][j] = acc;
            }
        }
        mirror(&mut p);
        if !x.iter().all(|v| v.is_finite()) || !p.iter().flatten().all(|v| v.is_finite()) {
            return false;
        }
        self.x = x;
        self.p = p;
        true
    }

    /// Update with the scalar measurement `z = h·x + v`, `v ~ N(0, r)`, Joseph form
    /// `P = (I − k hᵀ) P (I − k hᵀ)ᵀ + r k kᵀ`. Returns `false` (state unchanged) when `z`
    /// or `r` is not finite or the innovation variance is not positive.
    pub fn update(&mut self, h: &[f32; N], z: f32, r: f32) -> bool {
        if !z.is_finite() || !r.is_finite() || r < 0.0 {
            return false;
        }
        let mut ph = [0.0; N];
        for i in 0..N {
            for j in 0..N {
                ph[i] += self.p[i][j] * h[j];
            }
        }
        let mut s = r;
        let mut hx = 0.0;
        for i in 0..N {
            s += h[i] * ph[i];
            hx += h[i] * self.x[i];
        }
        if !positive_finite(s) {
            return false;
        }
        let inv_s = 1.0 / s;
        let k: [f32; N] = core::array::from_fn(|i| ph[i] * inv_s);
        let innovation = z - hx;
        let x: [f32; N] = core::array::from_fn(|i| self.x[i] + k[i] * innovation);
        // M = I − k hᵀ
        let mut m = [[0.0; N]; N];
        for i in 0..N {
            for j in 0..N {
                m[i][j] = if i == j { 1.0 } else { 0.0 } - k[i] * h[j];
            }
        }
        // MP
        let mut mp = [[0.0; N]; N];
        for i in 0..N {
            for l in 0..N {
                let mil = m[i][l];
                if mil != 0.0 {
                    for j in 0..N {
                        mp[i][j] += mil * self.p[l][j];
                    }
                }
            }
        }
        // (MP)Mᵀ + r k kᵀ, upper triangle then mirrored.
        let mut p = [[0.0; N]; N];
        for i in 0..N {
            for j in i..N {
                let mut acc = r * k[i] * k[j];
                for l in 0..N {
                    acc += mp[i][l] * m[j][l];
                }
                p[i][j] = acc;
            }
        }
        mirror(&mut p);
        if !x.iter().all(|v| v.is_finite()) || !p.iter().flatten().all(|v| v.is_finite()) {
            return false;
        }
        self.x = x;
        self.p = p;
        true
    }
}

/// Copy the upper triangle onto the lower one (exact symmetry).
fn mirror<const N: usize>(p: &mut Mat<N>) {
    for i in 0..N {
        for j in 0..i {
            p[i][j] = p[j][i];
        }
    }
}

/// Sanitise a step length: non-finite or negative → 0.
fn clean_dt(dt_s: f32) -> f32 {
    if positive_finite(dt_s) { dt_s } else { 0.0 }
}

// ---------------------------------------------------------------------------------------------
// Gyroscope [θ, ω]
// ---------------------------------------------------------------------------------------------

/// Parameters of the thesis gyro filter [`GyroKf`] (one axis).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GyroKfParams {
    /// Process noise on the angular acceleration. [`ProcessNoise::Continuous`]: PSD in
    /// (rad/s²)²/Hz = rad²/s³, `Q = q·[[Δt³/3, Δt²/2], [Δt²/2, Δt]]`.
    /// [`ProcessNoise::DiscreteWiener`]: variance of the per-step angular acceleration in
    /// (rad/s²)², `Q = q·[[Δt⁴/4, Δt³/2], [Δt³/2, Δt²]]`.
    pub q: f32,
    /// Which `Q` form.
    pub noise: ProcessNoise,
    /// Measurement noise variance `R` of the rate in (rad/s)², from a static recording.
    pub r_rad2_s2: f32,
    /// Initial covariance diagonal `[rad², (rad/s)²]`; `[0, 0]` as in the thesis.
    pub p0: [f32; 2],
}

impl Default for GyroKfParams {
    /// `q = 1 rad²/s³`, `R = (0.01 rad/s)²`, `P0 = 0`: defaults of the right order for a
    /// MEMS gyro at 100 Hz; measure `R` (static calibration) for real use.
    fn default() -> Self {
        Self {
            q: 1.0,
            noise: ProcessNoise::Continuous,
            r_rad2_s2: 1.0e-4,
            p0: [0.0; 2],
        }
    }
}

/// `A` and `Q` of the 2-state constant-rate model.
fn gyro_model(dt: f32, q: f32, noise: ProcessNoise) -> (Mat<2>, Mat<2>) {
    let a = [[1.0, dt], [0.0, 1.0]];
    let dt2 = dt * dt;
    let dt3 = dt2 * dt;
    let qm = match noise {
        ProcessNoise::Continuous => [[dt3 / 3.0, dt2 / 2.0], [dt2 / 2.0, dt]],
        ProcessNoise::DiscreteWiener => {
            let dt4 = dt2 * dt2;
            [[dt4 / 4.0, dt3 / 2.0], [dt3 / 2.0, dt2]]
        }
    };
    (a, scale(qm, q))
}

/// `m · q`.
fn scale<const N: usize>(mut m: Mat<N>, q: f32) -> Mat<N> {
    for row in &mut m {
        for v in row {
            *v *= q;
        }
    }
    m
}

/// The thesis gyro KF for one axis: state `[θ (rad), ω (rad/s)]`, measurement = rate (rad/s).
///
/// The angle is the integral of the filtered rate about this sensor axis, starting at 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GyroKf {
    params: GyroKfParams,
    kf: ScalarKf<2>,
}

impl GyroKf {
    /// State 0, covariance `diag(params.p0)`.
    pub fn new(params: GyroKfParams) -> Self {
        Self {
            params,
            kf: ScalarKf::new(params.p0),
        }
    }

    /// The parameters.
    pub const fn params(&self) -> &GyroKfParams {
        &self.params
    }

    /// Replace the measurement variance `R` in (rad/s)² (e.g. after a calibration).
    pub fn set_r(&mut self, r_rad2_s2: f32) {
        if r_rad2_s2.is_finite() && r_rad2_s2 >= 0.0 {
            self.params.r_rad2_s2 = r_rad2_s2;
        }
    }

    /// Back to state 0, covariance `diag(p0)`.
    pub fn reset(&mut self) {
        self.kf = ScalarKf::new(self.params.p0);
    }

    /// Propagate by `dt_s` seconds. Closed form of the generic [`ScalarKf::predict`] for
    /// `A = [[1, Δt], [0, 1]]` (same numbers, a third of the work).
    pub fn predict(&mut self, dt_s: f32) {
        let dt = clean_dt(dt_s);
        if dt == 0.0 {
            return;
        }
        let (_, q) = gyro_model(dt, self.params.q, self.params.noise);
        let [x0, x1] = self.kf.x;
        let [[p00, p01], [_, p11]] = self.kf.p;
        let x = [x0 + dt * x1, x1];
        let n00 = p00 + dt * (2.0 * p01 + dt * p11) + q[0][0];
        let n01 = p01 + dt * p11 + q[0][1];
        let n11 = p11 + q[1][1];
        let p = [[n00, n01], [n01, n11]];
        if x.iter().all(|v| v.is_finite()) && p.iter().flatten().all(|v| v.is_finite()) {
            self.kf.x = x;
            self.kf.p = p;
        }
    }

    /// Fuse one rate measurement in rad/s; `false` if it was rejected (non-finite). Closed
    /// form of the Joseph-form [`ScalarKf::update`] for `H = [0, 1]`.
    pub fn update(&mut self, z_rad_s: f32) -> bool {
        let r = self.params.r_rad2_s2;
        if !z_rad_s.is_finite() || !r.is_finite() || r < 0.0 {
            return false;
        }
        let [x0, x1] = self.kf.x;
        let [[p00, p01], [_, p11]] = self.kf.p;
        let s = p11 + r;
        if !positive_finite(s) {
            return false;
        }
        let inv_s = 1.0 / s;
        let (k0, k1) = (p01 * inv_s, p11 * inv_s);
        let innovation = z_rad_s - x1;
        let x = [x0 + k0 * innovation, x1 + k1 * innovation];
        // (I − k hᵀ) P (I − k hᵀ)ᵀ + r k kᵀ with I − k hᵀ = [[1, −k0], [0, m]].
        let m = 1.0 - k1;
        let row0 = [p00 - k0 * p01, p01 - k0 * p11];
        let n00 = row0[0] - k0 * row0[1] + r * k0 * k0;
        let n01 = row0[1] * m + r * k0 * k1;
        let n11 = m * p11 * m + r * k1 * k1;
        let p = [[n00, n01], [n01, n11]];
        if !x.iter().all(|v| v.is_finite()) || !p.iter().flatten().all(|v| v.is_finite()) {
            return false;
        }
        self.kf.x = x;
        self.kf.p = p;
        true
    }

    /// Predict by `dt_s`, then update with `z_rad_s` (skipped if not finite).
    pub fn step(&mut self, dt_s: f32, z_rad_s: f32) -> bool {
        self.predict(dt_s);
        self.update(z_rad_s)
    }

    /// Integrated angle in rad.
    pub fn angle_rad(&self) -> f32 {
        self.kf.x[0]
    }

    /// Filtered rate in rad/s.
    pub fn rate_rad_s(&self) -> f32 {
        self.kf.x[1]
    }

    /// Error covariance `[[rad², rad²/s], [rad²/s, (rad/s)²]]`.
    pub fn covariance(&self) -> [[f32; 2]; 2] {
        self.kf.p
    }

    /// The underlying filter (state and covariance).
    pub const fn inner(&self) -> &ScalarKf<2> {
        &self.kf
    }
}

// ---------------------------------------------------------------------------------------------
// Accelerometer [p, v, a]
// ---------------------------------------------------------------------------------------------

/// Parameters of the thesis accelerometer filter [`AccKf`] (one axis).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccKfParams {
    /// Process noise on the jerk. [`ProcessNoise::Continuous`]: PSD in (m/s³)²/Hz = m²/s⁵,
    /// `Q = q·[[Δt⁵/20, Δt⁴/8, Δt³/6], [Δt⁴/8, Δt³/3, Δt²/2], [Δt³/6, Δt²/2, Δt]]`.
    /// [`ProcessNoise::DiscreteWiener`]: variance of the per-step acceleration increment in
    /// (m/s²)², `Q = q·[[Δt⁴/4, Δt³/2, Δt²/2], [Δt³/2, Δt², Δt], [Δt²/2, Δt, 1]]`.
    pub q: f32,
    /// Which `Q` form.
    pub noise: ProcessNoise,
    /// Measurement noise variance `R` of the acceleration in (m/s²)².
    pub r_m2_s4: f32,
    /// Initial covariance diagonal `[m², (m/s)², (m/s²)²]`; zeros as in the thesis.
    pub p0: [f32; 3],
}

impl Default for AccKfParams {
    /// `q = 1 m²/s⁵`, `R = (0.02 m/s²)²`, `P0 = 0` (defaults of the right order; measure `R`).
    fn default() -> Self {
        Self {
            q: 1.0,
            noise: ProcessNoise::Continuous,
            r_m2_s4: 4.0e-4,
            p0: [0.0; 3],
        }
    }
}

/// `A` and `Q` of the 3-state constant-acceleration model.
fn acc_model(dt: f32, q: f32, noise: ProcessNoise) -> (Mat<3>, Mat<3>) {
    let dt2 = dt * dt;
    let dt3 = dt2 * dt;
    let dt4 = dt2 * dt2;
    let a = [[1.0, dt, dt2 / 2.0], [0.0, 1.0, dt], [0.0, 0.0, 1.0]];
    let qm = match noise {
        ProcessNoise::Continuous => {
            let dt5 = dt4 * dt;
            [
                [dt5 / 20.0, dt4 / 8.0, dt3 / 6.0],
                [dt4 / 8.0, dt3 / 3.0, dt2 / 2.0],
                [dt3 / 6.0, dt2 / 2.0, dt],
            ]
        }
        ProcessNoise::DiscreteWiener => [
            [dt4 / 4.0, dt3 / 2.0, dt2 / 2.0],
            [dt3 / 2.0, dt2, dt],
            [dt2 / 2.0, dt, 1.0],
        ],
    };
    (a, scale(qm, q))
}

/// The thesis accelerometer KF for one axis: state `[p (m), v (m/s), a (m/s²)]`,
/// measurement = acceleration with gravity removed (m/s²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccKf {
    params: AccKfParams,
    kf: ScalarKf<3>,
}

impl AccKf {
    /// State 0, covariance `diag(params.p0)`.
    pub fn new(params: AccKfParams) -> Self {
        Self {
            params,
            kf: ScalarKf::new(params.p0),
        }
    }

    /// The parameters.
    pub const fn params(&self) -> &AccKfParams {
        &self.params
    }

    /// Replace `R` in (m/s²)².
    pub fn set_r(&mut self, r_m2_s4: f32) {
        if r_m2_s4.is_finite() && r_m2_s4 >= 0.0 {
            self.params.r_m2_s4 = r_m2_s4;
        }
    }

    /// Back to state 0, covariance `diag(p0)`.
    pub fn reset(&mut self) {
        self.kf = ScalarKf::new(self.params.p0);
    }

    /// Propagate by `dt_s` seconds.
    pub fn predict(&mut self, dt_s: f32) {
        let dt = clean_dt(dt_s);
        if dt == 0.0 {
            return;
        }
        let (a, q) = acc_model(dt, self.params.q, self.params.noise);
        let _ = self.kf.predict(&a, &q);
    }

    /// Fuse one acceleration measurement in m/s² (gravity already removed).
    pub fn update(&mut self, z_m_s2: f32) -> bool {
        let h = [0.0, 0.0, 1.0];
        self.kf.update(&h, z_m_s2, self.params.r_m2_s4)
    }

    /// Predict by `dt_s`, then update with `z_m_s2` (skipped if not finite).
    pub fn step(&mut self, dt_s: f32, z_m_s2: f32) -> bool {
        self.predict(dt_s);
        self.update(z_m_s2)
    }

    /// Position in m (double integral; drifts, see the module doc).
    pub fn position_m(&self) -> f32 {
        self.kf.x[0]
    }

    /// Velocity in m/s (drifts).
    pub fn velocity_m_s(&self) -> f32 {
        self.kf.x[1]
    }

    /// Filtered acceleration in m/s².
    pub fn acceleration_m_s2(&self) -> f32 {
        self.kf.x[2]
    }

    /// Error covariance (rows of `[m, m/s, m/s²]` products).
    pub fn covariance(&self) -> [[f32; 3]; 3] {
        self.kf.p
    }

    /// The underlying filter.
    pub const fn inner(&self) -> &ScalarKf<3> {
        &self.kf
    }
}

// ---------------------------------------------------------------------------------------------
// Gyroscope with bias [θ, ω, b]
// ---------------------------------------------------------------------------------------------

/// Parameters of [`GyroBiasKf`] (one axis).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GyroBiasKfParams {
    /// Angular-acceleration process noise, as [`GyroKfParams::q`].
    pub q: f32,
    /// Which `Q` form for the `[θ, ω]` block.
    pub noise: ProcessNoise,
    /// Bias random-walk PSD in (rad/s)²/s: the bias variance grows by `q_bias·Δt` per step.
    pub q_bias_rad2_s3: f32,
    /// Gyro measurement noise variance in (rad/s)².
    pub r_rad2_s2: f32,
    /// Variance of the `ω = 0` pseudo-measurement applied at rest, in (rad/s)² (small: how
    /// still "at rest" is; e.g. tremor of a hand-held body).
    pub r_rest_rad2_s2: f32,
    /// Initial covariance diagonal `[rad², (rad/s)², (rad/s)²]`; the bias entry should be the
    /// variance of the prior bias (e.g. (0.01 rad/s)² after an old calibration).
    pub p0: [f32; 3],
}

impl Default for GyroBiasKfParams {
    /// `q = 1 rad²/s³`, `q_bias = 1e-6 (rad/s)²/s`, `R = (0.01 rad/s)²`,
    /// `R_rest = (0.001 rad/s)²`, `P0 = diag(0, 0, (0.01 rad/s)²)`.
    fn default() -> Self {
        Self {
            q: 1.0,
            noise: ProcessNoise::Continuous,
            q_bias_rad2_s3: 1.0e-6,
            r_rad2_s2: 1.0e-4,
            r_rest_rad2_s2: 1.0e-6,
            p0: [0.0, 0.0, 1.0e-4],
        }
    }
}

impl GyroBiasKfParams {
    /// Time constant in seconds of the bias estimate at rest, sampling every `dt_s`:
    /// `τ = −Δt / ln(1 − K)` with `K` the steady-state gain of a random walk (variance
    /// `q_bias·Δt` per step) observed once per step with variance `R` — the bias loop of this
    /// filter when `R_rest ≪ R` (the `ω = 0` pseudo-measurement pins the rate). **A bias step
    /// at rest is followed to within 5 % after 3.5τ** (`e^{−3.5} ≈ 3 %`, the rest of the margin
    /// covers a non-zero `R_rest`). Infinite when `q_bias` or `dt_s` is not positive.
    pub fn bias_time_constant_s(&self, dt_s: f32) -> f32 {
        let dt = clean_dt(dt_s);
        let positive = self.q_bias_rad2_s3 > 0.0 && self.r_rad2_s2 > 0.0;
        if !positive || dt == 0.0 {
            return f32::INFINITY;
        }
        let qd = self.q_bias_rad2_s3 * dt;
        let r = self.r_rad2_s2;
        // Steady-state prior variance: P⁻² − qd·P⁻ − qd·R = 0.
        let p_prior = 0.5 * (qd + libm::sqrtf(qd * qd + 4.0 * qd * r));
        let k = p_prior / (p_prior + r);
        -dt / libm::logf(1.0 - k)
    }
}

/// Gyro KF for one axis that carries the bias in its state: `[θ (rad), ω (rad/s), b (rad/s)]`,
/// `θ' = θ + ω Δt`, `ω` driven by white angular acceleration, `b` a random walk.
/// Measurement `z = ω + b + v`; at rest, also the pseudo-measurement `ω = 0`.
///
/// Without rest periods `ω` and `b` cannot be told apart and the bias estimate holds its last
/// value (its variance grows); every detected rest pulls it to the current offset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GyroBiasKf {
    params: GyroBiasKfParams,
    kf: ScalarKf<3>,
}

impl GyroBiasKf {
    /// State 0, covariance `diag(params.p0)`.
    pub fn new(params: GyroBiasKfParams) -> Self {
        Self {
            params,
            kf: ScalarKf::new(params.p0),
        }
    }

    /// State 0 except the bias, which starts at `bias_rad_s`.
    pub fn with_bias(params: GyroBiasKfParams, bias_rad_s: f32) -> Self {
        let mut s = Self::new(params);
        if bias_rad_s.is_finite() {
            s.kf.x[2] = bias_rad_s;
        }
        s
    }

    /// The parameters.
    pub const fn params(&self) -> &GyroBiasKfParams {
        &self.params
    }

    /// Replace the gyro measurement variance in (rad/s)².
    pub fn set_r(&mut self, r_rad2_s2: f32) {
        if r_rad2_s2.is_finite() && r_rad2_s2 >= 0.0 {
            self.params.r_rad2_s2 = r_rad2_s2;
        }
    }

    /// Propagate by `dt_s` seconds.
    pub fn predict(&mut self, dt_s: f32) {
        let dt = clean_dt(dt_s);
        if dt == 0.0 {
            return;
        }
        let (a2, q2) = gyro_model(dt, self.params.q, self.params.noise);
        let mut a = [[0.0; 3]; 3];
        let mut q = [[0.0; 3]; 3];
        a[2][2] = 1.0;
        for i in 0..2 {
            for j in 0..2 {
                a[i][j] = a2[i][j];
                q[i][j] = q2[i][j];
            }
        }
        q[2][2] = self.params.q_bias_rad2_s3.max(0.0) * dt;
        let _ = self.kf.predict(&a, &q);
    }

    /// Fuse a gyro reading `z = ω + b` in rad/s.
    pub fn update(&mut self, z_rad_s: f32) -> bool {
        let h = [0.0, 1.0, 1.0];
        self.kf.update(&h, z_rad_s, self.params.r_rad2_s2)
    }

    /// Fuse the rest pseudo-measurement `ω = 0`.
    pub fn update_rest(&mut self) -> bool {
        let h = [0.0, 1.0, 0.0];
        self.kf.update(&h, 0.0, self.params.r_rest_rad2_s2)
    }

    /// Predict by `dt_s`, then fuse `z_rad_s` (skipped if not finite) and, when `at_rest`,
    /// the `ω = 0` pseudo-measurement. Returns whether the gyro reading was fused.
    pub fn step(&mut self, dt_s: f32, z_rad_s: f32, at_rest: bool) -> bool {
        self.predict(dt_s);
        if at_rest {
            self.update_rest();
        }
        self.update(z_rad_s)
    }

    /// Integrated angle in rad.
    pub fn angle_rad(&self) -> f32 {
        self.kf.x[0]
    }

    /// Filtered, bias-free rate in rad/s.
    pub fn rate_rad_s(&self) -> f32 {
        self.kf.x[1]
    }

    /// Bias estimate in rad/s.
    pub fn bias_rad_s(&self) -> f32 {
        self.kf.x[2]
    }

    /// Standard deviation of the bias estimate in rad/s.
    pub fn bias_std_rad_s(&self) -> f32 {
        libm::sqrtf(self.kf.p[2][2].max(0.0))
    }

    /// Error covariance.
    pub fn covariance(&self) -> [[f32; 3]; 3] {
        self.kf.p
    }

    /// The underlying filter.
    pub const fn inner(&self) -> &ScalarKf<3> {
        &self.kf
    }
}

// ---------------------------------------------------------------------------------------------
// Raw baselines (SEED §2): rectangular integration, zero initial values
// ---------------------------------------------------------------------------------------------

/// The thesis's raw gyro baseline for one axis: `θ_k = θ_{k−1} + ω_k·Δt`, starting at 0.
/// Rate in rad/s, angle in rad. Non-finite rates and non-positive `dt_s` are skipped.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RateIntegrator {
    angle_rad: f32,
}

impl RateIntegrator {
    /// Angle 0.
    pub const fn new() -> Self {
        Self { angle_rad: 0.0 }
    }

    /// Integrate `rate_rad_s` over `dt_s`; returns the angle in rad.
    pub fn step(&mut self, dt_s: f32, rate_rad_s: f32) -> f32 {
        let dt = clean_dt(dt_s);
        if rate_rad_s.is_finite() {
            self.angle_rad += rate_rad_s * dt;
        }
        self.angle_rad
    }

    /// Integrated angle, rad.
    pub const fn angle_rad(&self) -> f32 {
        self.angle_rad
    }
}

/// The thesis's raw accelerometer baseline for one axis: `v_k = v_{k−1} + a_k·Δt`,
/// `p_k = p_{k−1} + v_k·Δt`, starting at rest at 0; `a_k` is the specific force minus the
/// at-rest mean (m/s²), valid only while the sensor does not rotate. Drifts without bound.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AccIntegrator {
    velocity_m_s: f32,
    position_m: f32,
}

impl AccIntegrator {
    /// At rest at 0.
    pub const fn new() -> Self {
        Self {
            velocity_m_s: 0.0,
            position_m: 0.0,
        }
    }

    /// Integrate `a_m_s2` (gravity removed) over `dt_s`.
    pub fn step(&mut self, dt_s: f32, a_m_s2: f32) {
        let dt = clean_dt(dt_s);
        if a_m_s2.is_finite() {
            self.velocity_m_s += a_m_s2 * dt;
        }
        self.position_m += self.velocity_m_s * dt;
    }

    /// Velocity, m/s.
    pub const fn velocity_m_s(&self) -> f32 {
        self.velocity_m_s
    }

    /// Position, m.
    pub const fn position_m(&self) -> f32 {
        self.position_m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_rate_gives_angle_ramp() {
        let mut kf = GyroKf::new(GyroKfParams {
            p0: [0.0, 1.0],
            ..GyroKfParams::default()
        });
        let dt = 0.01;
        for _ in 0..1000 {
            kf.step(dt, 0.5);
        }
        assert!((kf.rate_rad_s() - 0.5).abs() < 1e-4);
        // 10 s at 0.5 rad/s = 5 rad (the first step integrates the initial rate estimate 0).
        assert!((kf.angle_rad() - 5.0).abs() < 0.02, "{}", kf.angle_rad());
    }

    #[test]
    fn closed_form_gyro_kf_equals_generic() {
        for noise in [ProcessNoise::Continuous, ProcessNoise::DiscreteWiener] {
            let params = GyroKfParams {
                noise,
                p0: [0.3, 0.2],
                ..GyroKfParams::default()
            };
            let mut fast = GyroKf::new(params);
            let mut generic = ScalarKf::<2>::new(params.p0);
            for k in 0..500 {
                let dt = 0.004 + 0.001 * (k % 7) as f32;
                let z = libm::sinf(k as f32 * 0.05);
                fast.step(dt, z);
                let (a, q) = gyro_model(dt, params.q, noise);
                generic.predict(&a, &q);
                generic.update(&[0.0, 1.0], z, params.r_rad2_s2);
                for i in 0..2 {
                    assert!(
                        (fast.inner().x[i] - generic.x[i]).abs()
                            <= 1e-5 * (1.0 + generic.x[i].abs())
                    );
                    for j in 0..2 {
                        let (f, g) = (fast.inner().p[i][j], generic.p[i][j]);
                        assert!(
                            (f - g).abs() <= 1e-4 * g.abs() + 1e-12,
                            "P[{i}][{j}] {f} vs {g}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn p0_zero_starts_with_zero_gain() {
        let mut kf = GyroKf::new(GyroKfParams::default());
        kf.step(0.0, 1.0);
        assert_eq!(kf.rate_rad_s(), 0.0);
        kf.step(0.01, 1.0);
        assert!(kf.rate_rad_s() > 0.0);
    }

    #[test]
    fn nan_measurement_and_bad_dt_leave_state_finite() {
        let mut kf = GyroKf::new(GyroKfParams::default());
        kf.step(0.01, 0.2);
        let before = kf;
        assert!(!kf.step(f32::NAN, f32::NAN));
        assert!(!kf.step(-1.0, f32::INFINITY));
        assert_eq!(kf, before);
    }

    #[test]
    fn raw_baselines_integrate_rectangularly() {
        let mut g = RateIntegrator::new();
        let mut a = AccIntegrator::new();
        for _ in 0..100 {
            g.step(0.01, 0.3);
            a.step(0.01, 2.0);
        }
        g.step(0.01, f32::NAN);
        assert!((g.angle_rad() - 0.3).abs() < 1e-5);
        assert!((a.velocity_m_s() - 2.0).abs() < 1e-4);
        // Σ v_k Δt = 2·Δt²·(1 + … + 100) = 1.01 m (rectangular, vs 1.0 exact).
        assert!((a.position_m() - 1.01).abs() < 1e-3, "{}", a.position_m());
    }

    #[test]
    fn acc_kf_follows_constant_acceleration() {
        let mut kf = AccKf::new(AccKfParams {
            p0: [0.0, 0.0, 1.0],
            ..AccKfParams::default()
        });
        for _ in 0..100 {
            kf.step(0.01, 2.0);
        }
        assert!((kf.acceleration_m_s2() - 2.0).abs() < 1e-3);
        // v ≈ 2 m/s after 1 s, p ≈ 1 m.
        assert!((kf.velocity_m_s() - 2.0).abs() < 0.05);
        assert!((kf.position_m() - 1.0).abs() < 0.05);
    }
}
