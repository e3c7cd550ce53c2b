//! The dashboard without a window: one frame's CPU work and frame-time statistics, for the
//! frame benchmark, the headless tests and `examples/frame_time.rs`.
//!
//! [`frame`] is everything a frame costs the UI thread except the GPU upload: the egui pass of
//! the whole window (draining the worker's channels, panels, plots, chain view) and the
//! tessellation of its shapes into meshes.

use crate::app::GuiApp;

/// Runs one frame of `app` at `size_px` logical pixels; returns how many clipped primitives
/// (meshes) it produced.
pub fn frame(ctx: &egui::Context, app: &mut GuiApp, size_px: [f32; 2]) -> usize {
    let input = egui::RawInput {
        screen_rect: Some(egui::Rect::from_min_size(
            egui::Pos2::ZERO,
            egui::vec2(size_px[0], size_px[1]),
        )),
        ..Default::default()
    };
    let mut out = ctx.run_ui(input, |ui| app.ui(ui, None));
    out.textures_delta.clear();
    ctx.tessellate(out.shapes, out.pixels_per_point).len()
}

/// Summary of measured frame times, milliseconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameTimes {
    /// Frames measured.
    pub frames: usize,
    /// Mean frame time, ms.
    pub mean_ms: f64,
    /// Median, ms.
    pub p50_ms: f64,
    /// 99th percentile (nearest rank), ms.
    pub p99_ms: f64,
    /// Longest frame, ms.
    pub max_ms: f64,
}

impl FrameTimes {
    /// Statistics of `times_ms`; `None` when it is empty.
    pub fn of(times_ms: &[f64]) -> Option<Self> {
        if times_ms.is_empty() {
            return None;
        }
        let mut t = times_ms.to_vec();
        t.sort_by(f64::total_cmp);
        let rank = |q: f64| t[((q * t.len() as f64).ceil() as usize).clamp(1, t.len()) - 1];
        Some(Self {
            frames: t.len(),
            mean_ms: t.iter().sum::<f64>() / t.len() as f64,
            p50_ms: rank(0.5),
            p99_ms: rank(0.99),
            max_ms: t[t.len() - 1],
        })
    }

    /// Frames per second the mean frame time allows (one frame after the other).
    pub fn fps_at_mean(&self) -> f64 {
        1000.0 / self.mean_ms
    }
}

impl core::fmt::Display for FrameTimes {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "{} frames: mean {:.2} ms, p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms ({:.0} fps at the mean)",
            self.frames,
            self.mean_ms,
            self.p50_ms,
            self.p99_ms,
            self.max_ms,
            self.fps_at_mean()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::FrameTimes;

    #[test]
    fn frame_time_statistics() {
        let times: Vec<f64> = (1..=100).map(f64::from).collect();
        let s = FrameTimes::of(&times).unwrap();
        assert_eq!(s.frames, 100);
        assert!((s.mean_ms - 50.5).abs() < 1e-12);
        assert_eq!((s.p50_ms, s.p99_ms, s.max_ms), (50.0, 99.0, 100.0));
        assert!((s.fps_at_mean() - 1000.0 / 50.5).abs() < 1e-9);
        assert!(FrameTimes::of(&[]).is_none());
        assert!(s.to_string().starts_with("100 frames: mean 50.50 ms"));
    }
}
