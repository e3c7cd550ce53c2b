//! Plausibility of the magnetometer-free hinge angle on a real two-sensor recording without
//! ground truth (e.g. the Movella DOT knee logs): estimates the hinge axis from the gyros
//! ([`imu_core::calib::hinge::estimate_hinge_axes`]), then compares three knee angles:
//!
//! - **constrained**: two 6D filters + [`JointEstimator`] with the hinge constraint (no mag),
//! - **9D**: the twist about the axis of the relative orientation of two 9D filters (magnetometer
//!   heading on both sensors; indoors the field is rarely clean, so this is a cross-check, not
//!   ground truth),
//! - **6D free**: the same twist from two 6D filters without any heading correction (drifts).
//!
//! ```text
//! cargo run --release -p imu-core --example knee_eval -- FILE PARENT CHILD
//! ```

use std::error::Error;
use std::fs::File;
use std::io::{BufReader, Read};

use imu_core::ImuSample;
use imu_core::calib::hinge::{GyroPair, HingeParams, estimate_hinge_axes};
use imu_core::joint::{JointEstimator, JointKind, JointParams};
use imu_core::orientation::{OriFilter, OriParams, quat};

type Res<T> = Result<T, Box<dyn Error>>;

fn open(path: &str) -> Res<Box<dyn Read>> {
    let f = File::open(path).map_err(|e| format!("{path}: {e}"))?;
    Ok(if path.ends_with(".gz") {
        Box::new(flate2::read::GzDecoder::new(BufReader::new(f)))
    } else {
        Box::new(BufReader::new(f))
    })
}

fn read(path: &str, sensor: &str) -> Res<Vec<ImuSample>> {
    let mut rdr = csv::ReaderBuilder::new()
        .comment(Some(b'#'))
        .from_reader(open(path)?);
    let h = rdr.headers()?.clone();
    let col = |n: &str| {
        h.iter()
            .position(|x| x == n)
            .ok_or_else(|| format!("{path}: no column {n}"))
    };
    let t = col("t")?;
    let mut cols = Vec::new();
    for q in ["acc", "gyr", "mag"] {
        for a in ["x", "y", "z"] {
            cols.push(col(&format!("{sensor}.{q}_{a}")).ok());
        }
    }
    let mut out = Vec::new();
    for (line, r) in rdr.records().enumerate() {
        let r = r.map_err(|e| format!("{path}: record {}: {e}", line + 1))?;
        let ts: f64 = r[t]
            .parse()
            .map_err(|e| format!("{path}: record {}: t: {e}", line + 1))?;
        let v: Vec<f32> = cols
            .iter()
            .map(|c| c.and_then(|c| r[c].parse::<f32>().ok()).unwrap_or(f32::NAN))
            .collect();
        let mut s = ImuSample::empty((ts * 1e6).round() as u64);
        s.acc_m_s2 = [v[0], v[1], v[2]];
        s.gyr_rad_s = [v[3], v[4], v[5]];
        s.mag = [v[6], v[7], v[8]];
        out.push(s);
    }
    Ok(out)
}

/// Twist angle (rad) of `q` about the unit axis `j`.
fn twist(q: &[f32; 4], j: &[f32; 3]) -> f32 {
    2.0 * libm::atan2f(q[1] * j[0] + q[2] * j[1] + q[3] * j[2], q[0])
}

fn main() -> Res<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [file, parent, child] = args.as_slice() else {
        return Err("usage: knee_eval FILE PARENT CHILD".into());
    };
    let (p, c) = (read(file, parent)?, read(file, child)?);
    let pairs: Vec<GyroPair> = p
        .iter()
        .zip(&c)
        .map(|(a, b)| GyroPair::from_samples(a, b))
        .collect();
    let fit = estimate_hinge_axes(&pairs, &HingeParams::default())
        .map_err(|e| format!("axis estimation: {e}"))?;
    println!(
        "axis parent {:?} child {:?}; rms residual {:.3} rad/s of {:.3}; verdict {:?}",
        fit.axis_parent, fit.axis_child, fit.rms_residual_rad_s, fit.rms_rate_rad_s, fit.verdict
    );
    let mut joint = JointEstimator::new(JointParams::new(JointKind::Hinge {
        axis_parent: fit.axis_parent,
        axis_child: fit.axis_child,
    }));
    let (mut fp, mut fc) = (
        OriFilter::new(OriParams::default()),
        OriFilter::new(OriParams::default()),
    );
    let (mut con, mut nine, mut free) = (Vec::new(), Vec::new(), Vec::new());
    let j = fit.axis_parent;
    for (a, b) in p.iter().zip(&c) {
        let (oa, ob) = (fp.update(a), fc.update(b));
        let o = joint.update_from_outputs(a.t_us, &oa, &ob);
        con.push(o.angle_rad);
        let rel9 = quat::mul(&quat::conj(&oa.quat), &ob.quat);
        nine.push(twist(&rel9, &j));
        let rel6 = quat::mul(&quat::conj(&oa.quat_6d), &ob.quat_6d);
        free.push(twist(&rel6, &j));
    }
    // Compare after removing each series' mean offset (the zero pose is unknown).
    let diff_rms = |a: &[f32], b: &[f32]| {
        let d: Vec<f64> = a
            .iter()
            .zip(b)
            .map(|(x, y)| quat::wrap_pi(x - y) as f64)
            .collect();
        let m = d.iter().sum::<f64>() / d.len() as f64;
        (d.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / d.len() as f64)
            .sqrt()
            .to_degrees()
    };
    // Range of the unwrapped series (a twist near ±180° must not count as a full turn).
    let range = |a: &[f32]| {
        let (mut cur, mut lo, mut hi) = (a[0], a[0], a[0]);
        for w in a.windows(2) {
            cur += quat::wrap_pi(w[1] - w[0]);
            lo = lo.min(cur);
            hi = hi.max(cur);
        }
        (hi - lo).to_degrees()
    };
    let n = con.len();
    let (h1, h2) = (&con[..n / 2], &con[n / 2..]);
    let (n1, n2) = (&nine[..n / 2], &nine[n / 2..]);
    println!(
        "knee angle range: constrained {:.1}°, 9D {:.1}°, 6D free {:.1}°",
        range(&con),
        range(&nine),
        range(&free)
    );
    println!(
        "constrained vs 9D (offset removed): rms {:.2}° (first half {:.2}°, second half {:.2}°)",
        diff_rms(&con, &nine),
        diff_rms(h1, n1),
        diff_rms(h2, n2)
    );
    println!(
        "6D free vs 9D (offset removed): rms {:.2}°",
        diff_rms(&free, &nine)
    );
    Ok(())
}
