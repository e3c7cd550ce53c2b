//! Median filter: the output is always one of the window's inputs and equals the order
//! statistic of the last N samples.

#![allow(clippy::needless_range_loop)] // per-axis index arithmetic

use imu_core::median::{Median, Median3Axis};
use proptest::prelude::*;

fn check<const N: usize>(xs: &[f32]) -> Result<(), TestCaseError> {
    let mut m = Median::<N>::new();
    for (k, &x) in xs.iter().enumerate() {
        let out = m.push(x).expect("finite input");
        if k + 1 < N {
            prop_assert_eq!(out.value, x, "warm-up passes the newest sample through");
            continue;
        }
        let window = &xs[k + 1 - N..=k];
        prop_assert!(
            window.contains(&out.value),
            "output {} not in window {:?}",
            out.value,
            window
        );
        let mut sorted = window.to_vec();
        sorted.sort_by(|a, b| a.partial_cmp(b).unwrap());
        prop_assert_eq!(out.value, sorted[(N - 1) / 2]);
        prop_assert_eq!(out.replaced, out.value != x);
    }
    Ok(())
}

proptest! {
    #[test]
    fn median3_is_order_statistic(xs in prop::collection::vec(-1e3f32..1e3, 1..60)) {
        check::<3>(&xs)?;
    }

    #[test]
    fn median4_is_lower_middle(xs in prop::collection::vec(-1e3f32..1e3, 1..60)) {
        check::<4>(&xs)?;
    }

    #[test]
    fn median7_with_ties(xs in prop::collection::vec(prop_oneof![Just(0.0f32), Just(1.0), -5f32..5.0], 1..60)) {
        check::<7>(&xs)?;
    }

    /// Non-finite inputs never enter the window: the result equals filtering the finite ones.
    #[test]
    fn non_finite_inputs_are_skipped(xs in prop::collection::vec(prop_oneof![
        3 => -10f32..10.0,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
    ], 1..60)) {
        let mut with = Median3Axis::<3>::new();
        let mut clean = Median::<3>::new();
        for &x in &xs {
            let o = with.push([x, 0.0, x]);
            if x.is_finite() {
                let c = clean.push(x).unwrap();
                prop_assert_eq!(o.value[0], c.value);
                prop_assert_eq!(o.value[2], c.value);
                prop_assert!(!o.rejected[0]);
            } else {
                prop_assert!(o.rejected[0] && o.value[0].is_nan());
                prop_assert!(!o.rejected[1]);
            }
        }
    }
}

proptest! {
    /// The gated median outputs the plain median only when the newest sample jumps more than
    /// the gate away from it out of a quiet history (the two previous samples within half the
    /// gate of each other): that reading is held back. Otherwise it outputs the newest sample,
    /// plus the held-back part `reading − level` when the previous reading was held back and
    /// this one is still more than the gate away from that level on the same side (motion).
    #[test]
    fn gated_median_is_input_or_median(xs in prop::collection::vec(-10f32..10.0, 1..60), gate in 0f32..5.0) {
        let mut gated = Median::<3>::new();
        let mut plain = Median::<3>::new();
        let mut prev: Vec<f32> = Vec::new();
        let mut held: Option<(f32, f32)> = None;
        for &x in &xs {
            let g = gated.push_gated(x, gate).unwrap();
            let p = plain.push(x).unwrap();
            let quiet = prev.len() >= 2 && (prev[prev.len() - 1] - prev[prev.len() - 2]).abs() <= 0.5 * gate;
            if p.replaced && (x - p.value).abs() > gate && quiet {
                prop_assert_eq!(g.value, p.value);
                prop_assert!(g.replaced);
                held = Some((x, p.value));
            } else {
                let expect = match held.take() {
                    Some((spike, level)) if (x - level).abs() > gate
                        && ((x - level) > 0.0) == ((spike - level) > 0.0) => x + (spike - level),
                    _ => x,
                };
                prop_assert_eq!(g.value, expect);
                prop_assert!(!g.replaced);
            }
            prev.push(x);
        }
    }
}

/// Fast real motion (a rate ramp of 200 rad/s² sampled at 285 Hz: 0.7 rad/s per sample, twice
/// the gate) passes the gate unchanged once it has started; its very first sample, a jump out
/// of a still history, is indistinguishable from a spike and held back for one sample, then
/// added to the next (still moving) one: the integral — the rotation — is kept.
#[test]
fn gated_median_passes_fast_motion_unchanged() {
    let mut gated = Median::<3>::new();
    let dt = 1.0 / 285.0;
    let (mut sum_in, mut sum_out) = (0.0f64, 0.0f64);
    for k in 0..200 {
        let t = k as f32 * dt;
        let x = if k < 20 { 0.0 } else { 200.0 * (t - 20.0 * dt) }; // rad/s
        let g = gated.push_gated(x, 0.35).unwrap();
        sum_in += f64::from(x);
        sum_out += f64::from(g.value);
        match k {
            21 => assert!(
                g.replaced && g.value == 0.0,
                "the first moving sample is held back"
            ),
            22 => {
                let first = 200.0 * dt;
                assert!(
                    (g.value - (x + first)).abs() < 1e-5,
                    "and added to the next"
                );
            }
            k if k > 22 => {
                assert_eq!(g.value, x, "k {k}: sample passes unchanged in motion");
                assert!(!g.replaced);
            }
            _ => {}
        }
    }
    assert!((sum_in - sum_out).abs() < 1e-4, "{sum_in} vs {sum_out}");
}

/// A rate step out of rest (a tap, a motor starting) keeps its rotation; an isolated spike at
/// rest (the thesis's defect B) is removed, rotation and all.
#[test]
fn gated_median_keeps_a_step_and_removes_a_spike() {
    let run = |xs: &[f32]| {
        let mut gated = Median::<3>::new();
        xs.iter()
            .map(|&x| f64::from(gated.push_gated(x, 0.35).unwrap().value))
            .sum::<f64>()
    };
    let mut step = vec![0.01f32; 10];
    step.extend([1.5f32; 10]);
    let sum_in: f64 = step.iter().map(|&x| f64::from(x)).sum();
    assert!(
        (run(&step) - sum_in).abs() < 1e-5,
        "the step's rotation is kept"
    );
    let mut spike = vec![0.01f32; 20];
    spike[10] = 1.75; // ±100 °/s
    let clean: f64 = 20.0 * 0.01;
    assert!((run(&spike) - clean).abs() < 1e-5, "the spike is removed");
    // Negative steps and spikes alike.
    let neg: Vec<f32> = step.iter().map(|x| -x).collect();
    assert!((run(&neg) + sum_in).abs() < 1e-5);
    // A jump that turns back past the level is not motion in the jump's direction: removed.
    let mut flip = vec![0.0f32; 10];
    flip.extend([1.5, -1.5, -1.5, -1.5]);
    assert!((run(&flip) - (-4.5)).abs() < 1e-5);
}

#[test]
fn gated_median_has_no_lag_on_a_ramp_and_still_removes_spikes() {
    let mut gated = Median::<3>::new();
    let mut plain = Median::<3>::new();
    for k in 0..50 {
        let mut x = 0.05 * k as f32; // rising rate, 0.05 per sample
        if k == 30 {
            x += 1.7; // a spike
        }
        let g = gated.push_gated(x, 0.35).unwrap();
        let p = plain.push(x).unwrap();
        if k >= 2 && k != 30 {
            assert_eq!(g.value, x, "k {k}: gated passes the sample");
        }
        if k >= 2 && !(30..=32).contains(&k) {
            assert!(
                (p.value - (x - 0.05)).abs() < 1e-6,
                "k {k}: plain median lags one sample"
            );
        }
        if k == 30 {
            assert!(g.replaced && (g.value - 0.05 * 29.0).abs() < 1e-6);
        }
    }
}
