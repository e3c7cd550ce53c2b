//! Calibration: the thesis's single-axis correction (digest's worked numbers), least-squares
//! alignment (misalignment up to 10° recovered within 0.1° from noisy data), and hinge-axis
//! estimation from arbitrary motion (within 0.5° from noisy data, with a verdict).

mod kin_common;

use imu_core::calib::CalibError;
use imu_core::calib::alignment::{AlignmentAccumulator, DEFAULT_MIN_RATIO};
use imu_core::calib::hinge::{GyroPair, HingeParams, HingeVerdict, estimate_hinge_axes};
use imu_core::calib::single_axis::{PeakIntegrator, SingleAxisCorrection};
use kin_common::{Motion, Rng, Sine, Traj};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

fn close(a: f32, b: f32, tol: f32) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn single_axis_reproduces_the_digest_numbers() {
    // Equal signs (s = +1): (89, 1.5) → (88.96, 0) and (2, 87) → (0.53, 86.95).
    let c = SingleAxisCorrection::from_peaks(90.0, 89.0, 1.5).unwrap();
    assert_eq!(c.s, 1.0);
    assert!(
        close(c.beta_rad.to_degrees(), 0.9655, 1e-3),
        "β = {}°",
        c.beta_rad.to_degrees()
    );
    let [x, y] = c.apply_unscaled([89.0, 1.5]);
    assert!(close(x, 88.96, 0.005) && close(y, 0.0, 0.005), "{x} {y}");
    let [x, y] = c.apply_unscaled([2.0, 87.0]);
    assert!(close(x, 0.53, 0.01) && close(y, 86.95, 0.01), "{x} {y}");
    // k = 90 / 88.96 = 1.0117; scaled: (90.0, 0) and (0.54, 87.97).
    assert!(close(c.k, 1.0117, 1e-4), "k = {}", c.k);
    let [x, y] = c.apply([89.0, 1.5]);
    assert!(close(x, 90.0, 0.005) && close(y, 0.0, 0.005), "{x} {y}");
    let [x, y] = c.apply([2.0, 87.0]);
    assert!(close(x, 0.54, 0.01) && close(y, 87.97, 0.01), "{x} {y}");
    // The limit: a true 45°/45° motion measured as 46°/44° comes out as (45.8, 43.7).
    let [x, y] = c.apply([46.0, 44.0]);
    assert!(close(x, 45.8, 0.05) && close(y, 43.7, 0.05), "{x} {y}");
    // Opposite signs: s = −1 and the off-diagonal terms change sign.
    let c = SingleAxisCorrection::from_peaks(90.0, 89.0, -1.5).unwrap();
    assert_eq!(c.s, -1.0);
    let [x, y] = c.apply([89.0, -1.5]);
    assert!(close(x, 90.0, 0.005) && close(y, 0.0, 0.005), "{x} {y}");
    // Degenerate inputs are errors.
    assert_eq!(
        SingleAxisCorrection::from_peaks(90.0, 0.0, 0.0),
        Err(CalibError::Degenerate)
    );
    assert!(matches!(
        SingleAxisCorrection::from_peaks(f32::NAN, 1.0, 0.0),
        Err(CalibError::NonFinite { index: 0 })
    ));
}

#[test]
fn peak_integrator_finds_signed_peaks_of_a_0_90_0_move() {
    // Rotate 0 → 90° → 0 about a joint axis leaning 1° towards y: x reads cos, y sin.
    let lean = 1.0f32.to_radians();
    let mut p = PeakIntegrator::new();
    let dt = 0.01;
    for k in 0..300 {
        let w = if k < 150 { 1.0 } else { -1.0 } * core::f32::consts::FRAC_PI_2 / 1.5;
        p.update(w * lean.cos() * 1.01, w * lean.sin(), dt);
    }
    let c = p.finish(core::f32::consts::FRAC_PI_2).unwrap();
    assert!(close(c.beta_rad, lean, 1e-3), "{} vs {lean}", c.beta_rad);
    let mut g = [1.01 * lean.cos(), lean.sin(), 0.3];
    c.apply_rate(&mut g);
    assert!(
        close(g[0], 1.0, 2e-3) && g[1].abs() < 2e-3 && g[2] == 0.3,
        "{g:?}"
    );
    assert!(matches!(
        PeakIntegrator::new().finish(1.0),
        Err(CalibError::TooFewSamples { .. })
    ));
}

/// Rates of three commanded single-axis moves (about x, y, z of the reference frame, and a
/// mixed one), trapezoid speed profile, as the reference sees them.
fn robot_moves(axes: &[Vector3<f32>], rate_hz: f32) -> Vec<Vector3<f32>> {
    let mut out = Vec::new();
    for a in axes {
        let n = (1.5 * rate_hz) as usize;
        for k in 0..n {
            let t = k as f32 / n as f32;
            let speed = 1.2 * (t * 4.0).min(1.0).min((1.0 - t) * 4.0);
            out.push(a * speed);
        }
        // Back again.
        for k in 0..n {
            let t = k as f32 / n as f32;
            let speed = -1.2 * (t * 4.0).min(1.0).min((1.0 - t) * 4.0);
            out.push(a * speed);
        }
    }
    out
}

fn misaligned_fit(
    rng: &mut Rng,
    axes: &[Vector3<f32>],
    noise_rad_s: f64,
) -> (UnitQuaternion<f32>, f32, AlignmentAccumulator) {
    // Sensor → reference rotation of up to 10°, gyro scale 0.98..1.02.
    let axis = rng.unit_vector();
    let angle = rng.range(2.0, 10.0).to_radians();
    let truth: UnitQuaternion<f32> = UnitQuaternion::from_scaled_axis((axis * angle).cast::<f32>());
    let scale = rng.range(0.98, 1.02) as f32;
    let mut acc = AlignmentAccumulator::new();
    for w_ref in robot_moves(axes, 100.0) {
        // The sensor reads ω_s with ω_ref = scale·R·ω_s, plus noise.
        let w_s = truth.inverse_transform_vector(&w_ref) / scale;
        let noisy = w_s
            + Vector3::new(rng.normal(), rng.normal(), rng.normal()).cast::<f32>()
                * noise_rad_s as f32;
        acc.add(noisy.into(), w_ref.into()).unwrap();
    }
    (truth, scale, acc)
}

#[test]
fn wahba_recovers_misalignment_within_a_tenth_of_a_degree() {
    let mut rng = Rng(7);
    let axes = [Vector3::x(), Vector3::y(), Vector3::z()];
    // Gyro noise 0.01 rad/s RMS per sample at 100 Hz: about 2.5× the LPR503AL's noise density
    // (0.035 °/s/√Hz) over a 50 Hz bandwidth.
    for trial in 0..20 {
        let (truth, scale, acc) = misaligned_fit(&mut rng, &axes, 0.01);
        let fit = acc.solve_rotation(DEFAULT_MIN_RATIO).unwrap();
        let err_deg = fit.rotation.angle_to(&truth).to_degrees();
        eprintln!(
            "trial {trial}: misalignment {:.2}°, error {err_deg:.4}°",
            truth.angle().to_degrees()
        );
        assert!(err_deg < 0.1, "trial {trial}: {err_deg}°");
        assert!(
            close(fit.scale, scale, 2e-3),
            "trial {trial}: {} vs {scale}",
            fit.scale
        );
        assert_eq!(fit.observed_axes, 3);
        assert!(
            close(fit.rms_residual, 0.01 * 3f32.sqrt(), 0.005),
            "{}",
            fit.rms_residual
        );
    }
    // Two axes are enough for the rotation (not the z axis the thesis cannot fix).
    let (truth, _, acc) = misaligned_fit(&mut rng, &axes[..2], 0.01);
    let fit = acc.solve_rotation(DEFAULT_MIN_RATIO).unwrap();
    assert_eq!(fit.observed_axes, 2);
    assert!(fit.rotation.angle_to(&truth).to_degrees() < 0.1);
}

#[test]
fn one_axis_aligns_that_axis_only() {
    let mut rng = Rng(11);
    let (truth, _, acc) = misaligned_fit(&mut rng, &[Vector3::x()], 0.01);
    let fit = acc.solve_rotation(DEFAULT_MIN_RATIO).unwrap();
    assert_eq!(fit.observed_axes, 1);
    // The sensor-frame image of the joint axis maps onto the joint axis.
    let a_sensor = truth.inverse_transform_vector(&Vector3::x());
    let mapped = fit.rotation * a_sensor;
    assert!(mapped.angle(&Vector3::x()).to_degrees() < 0.1);
}

#[test]
fn general_matrix_needs_three_axes_and_recovers_coupling() {
    let mut rng = Rng(3);
    // Non-orthogonal sensor: ω_ref = A·ω_s with cross-coupling and per-axis scale.
    let a_true = Matrix3::new(1.02, 0.015, -0.01, 0.02, 0.99, 0.012, -0.005, 0.01, 1.01f32);
    let mut acc = AlignmentAccumulator::new();
    let a_inv = a_true.try_inverse().unwrap();
    for w_ref in robot_moves(&[Vector3::x(), Vector3::y(), Vector3::z()], 100.0) {
        let w_s = a_inv * w_ref
            + Vector3::new(rng.normal(), rng.normal(), rng.normal()).cast::<f32>() * 0.01;
        acc.add(w_s.into(), w_ref.into()).unwrap();
    }
    let fit = acc.solve_matrix(DEFAULT_MIN_RATIO).unwrap();
    assert!((fit.matrix - a_true).abs().max() < 2e-3, "{}", fit.matrix);
    // Two axes only: the third direction is not excited.
    let mut acc = AlignmentAccumulator::new();
    for w_ref in robot_moves(&[Vector3::x(), Vector3::y()], 100.0) {
        let w_s = a_inv * w_ref
            + Vector3::new(rng.normal(), rng.normal(), rng.normal()).cast::<f32>() * 0.01;
        acc.add(w_s.into(), w_ref.into()).unwrap();
    }
    assert!(matches!(
        acc.solve_matrix(DEFAULT_MIN_RATIO),
        Err(CalibError::NotExcited { .. })
    ));
    assert!(matches!(
        acc.add([f32::NAN, 0.0, 0.0], [0.0; 3]),
        Err(CalibError::NonFinite { .. })
    ));
    assert!(matches!(
        AlignmentAccumulator::new().solve_rotation(DEFAULT_MIN_RATIO),
        Err(CalibError::TooFewSamples { .. })
    ));
}

/// Rate pairs (with both sensors' specific forces: gravity, no lever arms) of a hinge between
/// two sensors with random mounts, parent moving as `root`.
fn hinge_pairs(
    rng: &mut Rng,
    root: Traj,
    joint: Traj,
    noise_rad_s: f64,
    seconds: f64,
) -> (Vec<GyroPair>, Vector3<f64>, Vector3<f64>) {
    let m1 = UnitQuaternion::from_scaled_axis(rng.unit_vector() * rng.range(0.0, 3.0));
    let m2 = UnitQuaternion::from_scaled_axis(rng.unit_vector() * rng.range(0.0, 3.0));
    let axis = match joint {
        Traj::Hinge { axis, .. } => axis,
        Traj::Spherical { .. } => Vector3::x(),
    };
    let motion = Motion {
        root,
        joints: vec![joint],
    };
    let mut pairs = Vec::new();
    let rate_hz = 100.0;
    // Accelerometer noise from its own generator: the rate data stay those of the gyro-only fit.
    let mut acc_rng = Rng(rng.0 ^ 0xACC);
    for k in 0..(seconds * rate_hz) as usize {
        let t = k as f64 / rate_hz;
        let w = motion.body_rates(t);
        let mut n = || Vector3::new(rng.normal(), rng.normal(), rng.normal()) * noise_rad_s;
        let w1 = m1.inverse_transform_vector(&w[0]) + n();
        let w2 = m2.inverse_transform_vector(&w[1]) + n();
        // Gravity's specific force in each sensor frame, with accelerometer noise.
        let abs = motion.absolute(t);
        let up = Vector3::z() * 9.80665;
        let mut an = || {
            Vector3::new(acc_rng.normal(), acc_rng.normal(), acc_rng.normal()) * (2.5 * noise_rad_s)
        };
        let a1 = (abs[0] * m1).inverse_transform_vector(&up) + an();
        let a2 = (abs[1] * m2).inverse_transform_vector(&up) + an();
        let f = |v: Vector3<f64>| [v.x as f32, v.y as f32, v.z as f32];
        pairs.push(GyroPair::rates(f(w1), f(w2)).with_acc(f(a1), f(a2)));
    }
    // Zero pose identity: the axis is the same in both segment frames.
    (
        pairs,
        m1.inverse_transform_vector(&axis),
        m2.inverse_transform_vector(&axis),
    )
}

fn rich_root(rng: &mut Rng) -> Traj {
    Traj::Spherical {
        roll: Sine::new(0.0, 0.6, rng.range(0.1, 0.3), rng.range(0.0, 6.0)),
        pitch: Sine::new(0.0, 0.5, rng.range(0.1, 0.3), rng.range(0.0, 6.0)),
        yaw: Sine::new(0.0, 1.0, rng.range(0.05, 0.2), rng.range(0.0, 6.0)),
    }
}

fn angle_deg(a: [f32; 3], b: &Vector3<f64>) -> f64 {
    Vector3::new(f64::from(a[0]), f64::from(a[1]), f64::from(a[2]))
        .angle(b)
        .to_degrees()
}

#[test]
fn hinge_axis_recovered_within_half_a_degree_from_noisy_data() {
    let mut rng = Rng(2014);
    for trial in 0..5 {
        let axis = rng.unit_vector();
        let joint = Traj::Hinge {
            axis,
            angle: Sine::new(0.5, 0.9, rng.range(0.2, 0.5), 0.0),
        };
        let root = rich_root(&mut rng);
        let (pairs, j1, j2) = hinge_pairs(&mut rng, root, joint, 0.02, 60.0);
        let fit = estimate_hinge_axes(&pairs, &HingeParams::default()).unwrap();
        // Compare up to the overall sign (a hinge axis and its negative are the same joint).
        let flip = if angle_deg(fit.axis_parent, &j1) > 90.0 {
            -1.0
        } else {
            1.0
        };
        let e1 = angle_deg(fit.axis_parent, &(j1 * flip));
        let e2 = angle_deg(fit.axis_child, &(j2 * flip));
        eprintln!("trial {trial}: errors {e1:.3}° {e2:.3}°, {fit:?}");
        assert!(e1 < 0.5 && e2 < 0.5, "trial {trial}: {e1}° {e2}° {fit:?}");
        assert_eq!(fit.verdict, HingeVerdict::Reliable, "{fit:?}");
        assert!(fit.sign_correlation > 0.3, "{fit:?}");
        // The chosen relative sign agrees with gravity (g₁·j₁ = g₂·j₂ for a hinge).
        assert!(fit.gravity_sign_correlation > 0.5, "{fit:?}");
        assert!(
            fit.axis_sigma_rad[0].to_degrees() < 0.5 && fit.axis_sigma_rad[1].to_degrees() < 0.5
        );
        // The joint's own rate: amplitude 0.9 rad at f Hz is 0.9·2πf/√2 rms.
        let Traj::Hinge { angle, .. } = joint else {
            unreachable!()
        };
        let truth = angle.amp * std::f64::consts::TAU * angle.freq_hz / 2f64.sqrt();
        let got = f64::from(fit.rms_joint_rate_rad_s);
        assert!(
            (got - truth).abs() < 0.1 * truth,
            "trial {trial}: joint rate {got:.4} rad/s rms, truth {truth:.4}"
        );
    }
}

/// A joint that turns by ±2° while its segments turn together by tens of degrees: every axis
/// pair `j₁ = R·j₂` almost fits the common motion, so a small systematic error of the rates
/// (a 0.6 °/s bias on each sensor here, as an unknown start bias leaves) moves the fit along
/// that family — here by 6° with a σ of 0.5° and an eigenvalue ratio of 5e-3, both of which
/// passed — so only the joint-rate criterion calls it weak.
#[test]
fn barely_turning_joint_is_weak_excitation() {
    let mut rng = Rng(21);
    let axis = rng.unit_vector();
    let joint = Traj::Hinge {
        axis,
        angle: Sine::new(0.0, 2f64.to_radians(), 0.3, 0.0),
    };
    // A slow common motion (≈ 0.2 rad/s): the eigenvalue ratio of the fit stays well above its
    // threshold, as on the simulated chains (see `HingeParams::min_joint_rate_rad_s`).
    let root = Traj::Spherical {
        roll: Sine::new(0.0, 0.3, 0.11, 0.4),
        pitch: Sine::new(0.0, 0.25, 0.07, 1.9),
        yaw: Sine::new(0.0, 0.4, 0.05, 3.1),
    };
    let (mut pairs, j1, j2) = hinge_pairs(&mut rng, root, joint, 0.005, 30.0);
    let bias = 0.6f32.to_radians();
    for p in &mut pairs {
        p.parent_rad_s[0] += bias;
        p.child_rad_s[1] -= bias;
    }
    let fit = estimate_hinge_axes(&pairs, &HingeParams::default()).unwrap();
    let flip = if angle_deg(fit.axis_parent, &j1) > 90.0 {
        -1.0
    } else {
        1.0
    };
    let (e1, e2) = (
        angle_deg(fit.axis_parent, &(j1 * flip)),
        angle_deg(fit.axis_child, &(j2 * flip)),
    );
    eprintln!("axis errors {e1:.1}° {e2:.1}°, {fit:?}");
    // (0.035 rad at 0.3 Hz: 0.047 rad/s rms at most, less along a wrong axis.)
    assert!(fit.rms_joint_rate_rad_s < 0.05, "{fit:?}");
    assert_eq!(fit.verdict, HingeVerdict::WeakExcitation, "{fit:?}");
}

#[test]
fn still_parent_is_flagged_as_weak_excitation() {
    let mut rng = Rng(5);
    let axis = rng.unit_vector();
    let joint = Traj::Hinge {
        axis,
        angle: Sine::new(0.0, 1.0, 0.3, 0.0),
    };
    let still = Traj::Hinge {
        axis: Vector3::z(),
        angle: Sine::ZERO,
    };
    let (pairs, _, j2) = hinge_pairs(&mut rng, still, joint, 0.02, 30.0);
    let fit = estimate_hinge_axes(&pairs, &HingeParams::default()).unwrap();
    eprintln!("{fit:?}");
    assert_eq!(fit.verdict, HingeVerdict::WeakExcitation, "{fit:?}");
    // The child's axis is still found (it is the only direction the child turns about).
    let e2 = angle_deg(fit.axis_child, &j2).min(angle_deg(fit.axis_child, &-j2));
    assert!(e2 < 1.0, "{e2}");
}

#[test]
fn spherical_joint_is_a_poor_hinge_fit() {
    let mut rng = Rng(9);
    let joint = Traj::Spherical {
        roll: Sine::new(0.0, 0.8, 0.3, 0.0),
        pitch: Sine::new(0.0, 0.7, 0.23, 1.0),
        yaw: Sine::new(0.0, 0.9, 0.17, 2.0),
    };
    let root = rich_root(&mut rng);
    let (pairs, _, _) = hinge_pairs(&mut rng, root, joint, 0.02, 30.0);
    let fit = estimate_hinge_axes(&pairs, &HingeParams::default()).unwrap();
    eprintln!("{fit:?}");
    assert_eq!(fit.verdict, HingeVerdict::PoorFit, "{fit:?}");
}

#[test]
fn too_few_samples_is_an_error() {
    let pairs = [GyroPair::rates([0.0; 3], [0.0; 3]); 100];
    assert!(matches!(
        estimate_hinge_axes(&pairs, &HingeParams::default()),
        Err(CalibError::TooFewSamples { got: 0, .. })
    ));
}
