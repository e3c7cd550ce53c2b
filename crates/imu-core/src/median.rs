//! Causal running median over the last `N` samples (SEED §2, defect B: N = 3 removes the
//! isolated ±100 °/s spikes the LPR503AL produced at rest).
//!
//! `m_k = median(x_{k−N+1}, …, x_k)`. For odd `N` this is the middle order statistic; for even
//! `N` the lower middle one (index `(N − 1) / 2` of the sorted window), so the output is always
//! one of the inputs. Until `N` samples have been seen the newest sample passes through
//! unchanged (no spike removal yet). A median of 3 removes single-sample outliers, not pairs,
//! and delays a step edge by one sample. Units are those of the input (the filter is
//! unit-agnostic and commutes with a constant offset, so it may run before or after bias
//! removal).

// Per-axis arithmetic over several parallel arrays reads best with an index.
#![allow(clippy::needless_range_loop)]

use crate::types::Vec3;

/// Output of one median step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MedianOutput {
    /// The median of the window (same unit as the input).
    pub value: f32,
    /// `true` when the newest sample was treated as an outlier and replaced by the median.
    /// (The spike gate's output can also differ from the input without it: a held-back
    /// reading that proved to be motion is added to the next one, see
    /// [`Median::push_gated`].)
    pub replaced: bool,
}

/// Causal running median of the last `N` finite samples of one signal (`N ≥ 1`; `N = 0`
/// behaves as `N = 1`, a pass-through).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Median<const N: usize> {
    buf: [f32; N],
    /// Next write position in `buf`.
    head: usize,
    /// Number of valid samples in `buf` (saturates at `N`).
    len: usize,
    /// The spike gate's last held-back reading, `[reading, level it jumped from]`; `NAN` when
    /// none is pending ([`push_gated`](Self::push_gated)).
    held: [f32; 2],
}

impl<const N: usize> Default for Median<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> Median<N> {
    /// An empty filter.
    pub const fn new() -> Self {
        Self {
            buf: [0.0; N],
            head: 0,
            len: 0,
            held: [f32::NAN; 2],
        }
    }

    /// Forget all samples.
    pub fn reset(&mut self) {
        self.head = 0;
        self.len = 0;
        self.held = [f32::NAN; 2];
    }

    /// Number of samples held (at most `N`).
    pub const fn len(&self) -> usize {
        self.len
    }

    /// Whether no sample is held.
    pub const fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Push one sample and return the median of the window.
    ///
    /// A non-finite `x` (NaN, ±inf) is rejected: the window is left unchanged and `None` is
    /// returned, so an invalid reading never enters the window.
    #[cfg_attr(not(target_os = "none"), inline(always))]
    pub fn push(&mut self, x: f32) -> Option<MedianOutput> {
        if !x.is_finite() {
            return None;
        }
        if N == 0 {
            return Some(MedianOutput {
                value: x,
                replaced: false,
            });
        }
        self.buf[self.head] = x;
        self.head = if self.head + 1 >= N { 0 } else { self.head + 1 };
        if self.len < N {
            self.len += 1;
        }
        if self.len < N {
            return Some(MedianOutput {
                value: x,
                replaced: false,
            });
        }
        let value = self.median_of_full_window();
        Some(MedianOutput {
            value,
            replaced: value.to_bits() != x.to_bits(),
        })
    }

    /// Push one sample through a **spike gate**: the newest sample passes unchanged unless
    /// it jumps by more than `gate` (same unit as the input) away from the window median
    /// **out of a quiet history** — the other samples of the window agree with each other
    /// within `gate / 2` — in which case the median is output and `replaced` is set.
    ///
    /// This is the thesis's defect B (isolated ±100 °/s readings while the module is still):
    /// a spike is a jump out of a steady signal. In motion the history is not steady and the
    /// sample passes unchanged, so the gate adds no lag where the plain median hurts most
    /// (a plain median of 3 on a rising ramp returns the previous sample; gating on the jump
    /// alone substituted that lagged value exactly at the fastest moments: BROAD trial 06,
    /// 9D total 4.6° → 8.6°). A NaN or negative `gate` gives the plain median.
    ///
    /// A spike is a *single* reading away from the signal; a jump whose next reading is still
    /// more than `gate` away from the level it jumped from, on the same side, was the first
    /// reading of real motion (a rate step, a tap): that next reading is output with the
    /// held-back part `reading − level` added, so the integral of the signal (a gyro's
    /// rotation) is kept, one sample late, instead of losing the motion's first sample
    /// (measured on BROAD trial 24, tapping: without this the gate cost 0.12° of 6D and 0.18° of
    /// 9D total RMSE). A reading that returns to the level leaves the spike removed. A
    /// non-finite reading in between drops the pending spike.
    #[cfg_attr(not(target_os = "none"), inline(always))]
    pub fn push_gated(&mut self, x: f32, gate: f32) -> Option<MedianOutput> {
        let [spike, level] = self.held;
        self.held = [f32::NAN; 2];
        let m = self.push(x)?;
        let plain = gate.is_nan() || gate < 0.0;
        if plain {
            return Some(m);
        }
        // (`&`, not `&&`: whether the median replaced the reading is as random as the noise,
        // and a branch on it alone mispredicts; replaced and jumped together are rare.)
        let jumped = f32::abs(x - m.value) > gate;
        if (m.replaced & jumped) && self.history_spread() <= 0.5 * gate {
            self.held = [x, m.value];
            return Some(m);
        }
        // (A pending spike is NaN-free; `NAN` compares false.)
        let away = x - level;
        let moved = f32::abs(away) > gate && (away > 0.0) == (spike - level > 0.0);
        Some(MedianOutput {
            value: if moved { x + (spike - level) } else { x },
            replaced: false,
        })
    }

    /// Largest minus smallest of the window's samples other than the newest (0 when fewer
    /// than two are held).
    fn history_spread(&self) -> f32 {
        if N == 3 && self.len == 3 {
            // The two samples other than the newest: the one at `head` (the oldest) and the
            // one after it. `hi − lo` of two finite values is their absolute difference.
            let a = self.buf[self.head % 3];
            let b = self.buf[(self.head + 1) % 3];
            return f32::abs(a - b);
        }
        let newest = if self.head == 0 { N - 1 } else { self.head - 1 };
        let mut lo = f32::INFINITY;
        let mut hi = f32::NEG_INFINITY;
        for (i, v) in self.buf.iter().enumerate().take(self.len) {
            if i != newest {
                lo = lo.min(*v);
                hi = hi.max(*v);
            }
        }
        if hi >= lo { hi - lo } else { 0.0 }
    }

    /// The lower-middle order statistic of the full window (insertion sort; N is small).
    fn median_of_full_window(&self) -> f32 {
        if N == 3 {
            // The thesis's window: branch-free (the sort's data-dependent branches were most
            // of the pipeline's mispredictions). The window only holds finite values.
            // Plain selects rather than `f32::min`/`max`: x86 turns them into `minss`/`maxss`,
            // and the Cortex-M4F (no `vminnm`) into a compare and a conditional move, without
            // the NaN handling `min`/`max` need there.
            let (a, b, c) = (self.buf[0], self.buf[1], self.buf[2]);
            let (lo, hi) = if a < b { (a, b) } else { (b, a) };
            let m = if c < hi { c } else { hi };
            return if m > lo { m } else { lo };
        }
        let mut s = self.buf;
        for i in 1..N {
            let v = s[i];
            let mut j = i;
            while j > 0 && s[j - 1] > v {
                s[j] = s[j - 1];
                j -= 1;
            }
            s[j] = v;
        }
        s[(N - 1) / 2]
    }
}

/// Output of one [`Median3Axis`] step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Median3Output {
    /// Median per axis (same unit and frame as the input); `NAN` where the input was not finite.
    pub value: Vec3,
    /// Per axis: the output replaced the newest input (spike removed).
    pub replaced: [bool; 3],
    /// Per axis: the input was not finite and was rejected.
    pub rejected: [bool; 3],
}

impl Median3Output {
    /// Whether any axis had its newest input replaced.
    pub fn any_replaced(&self) -> bool {
        self.replaced.iter().any(|&r| r)
    }
}

/// One [`Median`] per axis of a 3-axis signal (axes filtered independently, as in the thesis).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Median3Axis<const N: usize> {
    axes: [Median<N>; 3],
}

impl<const N: usize> Median3Axis<N> {
    /// An empty filter.
    pub const fn new() -> Self {
        Self {
            axes: [Median::new(), Median::new(), Median::new()],
        }
    }

    /// Forget all samples.
    pub fn reset(&mut self) {
        for a in &mut self.axes {
            a.reset();
        }
    }

    /// Push one 3-axis sample through the spike gate of [`Median::push_gated`] (per axis);
    /// `None` = plain median.
    #[cfg_attr(not(target_os = "none"), inline(always))]
    pub fn push_gated(&mut self, x: Vec3, gate: Option<f32>) -> Median3Output {
        let Some(gate) = gate else {
            return self.push(x);
        };
        let mut out = Median3Output {
            value: [f32::NAN; 3],
            replaced: [false; 3],
            rejected: [false; 3],
        };
        for i in 0..3 {
            match self.axes[i].push_gated(x[i], gate) {
                Some(m) => {
                    out.value[i] = m.value;
                    out.replaced[i] = m.replaced;
                }
                None => out.rejected[i] = true,
            }
        }
        out
    }

    /// Push one 3-axis sample; non-finite axes are rejected (window unchanged, output `NAN`).
    #[cfg_attr(not(target_os = "none"), inline(always))]
    pub fn push(&mut self, x: Vec3) -> Median3Output {
        let mut out = Median3Output {
            value: [f32::NAN; 3],
            replaced: [false; 3],
            rejected: [false; 3],
        };
        for i in 0..3 {
            match self.axes[i].push(x[i]) {
                Some(m) => {
                    out.value[i] = m.value;
                    out.replaced[i] = m.replaced;
                }
                None => out.rejected[i] = true,
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn removes_single_spike_not_pair() {
        let mut m = Median::<3>::new();
        let xs = [0.0, 0.0, 100.0, 0.0, 0.0, 100.0, 100.0, 0.0];
        let out: [f32; 8] = core::array::from_fn(|i| m.push(xs[i]).unwrap().value);
        assert_eq!(out, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 100.0, 100.0]);
    }

    #[test]
    fn nan_is_rejected_and_window_kept() {
        let mut m = Median::<3>::new();
        for x in [1.0, 2.0, 3.0] {
            m.push(x);
        }
        assert!(m.push(f32::NAN).is_none());
        assert!(m.push(f32::INFINITY).is_none());
        let o = m.push(10.0).unwrap();
        // window is now 2, 3, 10
        assert_eq!(o.value, 3.0);
        assert!(o.replaced);
    }

    #[test]
    fn even_n_uses_lower_middle() {
        let mut m = Median::<4>::new();
        for x in [4.0, 1.0, 3.0] {
            m.push(x);
        }
        assert_eq!(m.push(2.0).unwrap().value, 2.0);
    }
}
