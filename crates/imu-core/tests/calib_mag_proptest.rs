//! Property test of the magnetometer calibration (`imu_core::calib::magnetic`): for random hard
//! iron (up to 60 µT per axis, beyond the earth field), random symmetric soft iron (scale up to
//! ±8 %, coupling up to ±4 %: axis ratios within the 1.5 the fit accepts), a random field (25–65 µT, any dip) and a random noise level, readings
//! over the whole sphere of orientations give the hard iron back, a soft-iron matrix that undoes
//! the distortion, and a constant corrected magnitude; the same readings confined to a turn
//! about one axis are refused, never fitted.

use imu_core::calib::CalibError;
use imu_core::calib::magnetic::{MagCalibrator, MagCriteria, MagModel, fit_trimmed};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use proptest::prelude::*;

fn unit(v: [f64; 3]) -> Vector3<f64> {
    let v = Vector3::from(v);
    if v.norm() < 1e-6 {
        Vector3::x()
    } else {
        v.normalize()
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn recovers_random_hard_and_soft_iron(
        b in prop::array::uniform3(-60.0f64..60.0),
        diag in prop::array::uniform3(-0.08f64..0.08),
        off in prop::array::uniform3(-0.04f64..0.04),
        field_ut in 25.0f64..65.0,
        dip_deg in -80.0f64..80.0,
        noise_ut in 0.0f64..0.4,
        seed in any::<u64>(),
    ) {
        // Eigenvalues within 1 ± 0.16: an axis ratio below the 1.5 the fit accepts.
        let d = Matrix3::new(
            1.0 + diag[0], off[0], off[1],
            off[0], 1.0 + diag[1], off[2],
            off[1], off[2], 1.0 + diag[2],
        );
        let dip = dip_deg.to_radians();
        let h = Vector3::new(dip.cos(), 0.0, -dip.sin()) * field_ut;
        // Deterministic pseudo-random orientations and noise from the seed.
        let mut s = seed | 1;
        let mut next = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let readings: Vec<[f32; 3]> = (0..2000)
            .map(|_| {
                let axis = unit([next() - 0.5, next() - 0.5, next() - 0.5]);
                let q = UnitQuaternion::from_scaled_axis(axis * (next() * std::f64::consts::PI));
                let n = Vector3::new(next() - 0.5, next() - 0.5, next() - 0.5) * (noise_ut * 3.46);
                let m = d * (q.inverse() * h) + Vector3::from(b) + n;
                [m.x as f32, m.y as f32, m.z as f32]
            })
            .collect();
        let fit = fit_trimmed(&readings, MagModel::Auto, &MagCriteria::default()).unwrap();
        prop_assert_eq!(fit.model, MagModel::HardAndSoftIron);
        for i in 0..3 {
            prop_assert!((f64::from(fit.hard_iron[i]) - b[i]).abs() < 0.02 * field_ut + 0.1,
                "hard iron {:?} vs {:?}", fit.hard_iron, b);
        }
        let w = Matrix3::from_fn(|r, c| f64::from(fit.soft_iron[r][c]));
        let wd = w * d * (field_ut / f64::from(fit.field_norm));
        prop_assert!((wd - Matrix3::identity()).norm() < 0.03, "W·D = {}", wd);
        prop_assert!(f64::from(fit.residual_rel) < 0.01 + noise_ut / field_ut, "{:?}", fit);

        // A turn about one sensor axis only: one direction of the field never changes.
        let mut flat = MagCalibrator::new();
        for k in 0..2000 {
            let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), f64::from(k) * 0.01);
            let m = d * (q.inverse() * h) + Vector3::from(b);
            flat.push([m.x as f32, m.y as f32, m.z as f32]);
        }
        let refused = flat.fit(MagModel::Auto, &MagCriteria::default());
        prop_assert!(
            matches!(refused, Err(CalibError::NotExcited { .. } | CalibError::Degenerate)),
            "{:?}", refused
        );
    }
}
