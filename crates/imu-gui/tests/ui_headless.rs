//! Headless checks of the UI thread alone: frame time with 32 modules and bounded memory.

use std::time::Instant;

use imu_gui::app::{GuiApp, ModuleSelection};
use imu_gui::headless::{FrameTimes, frame};
use imu_gui::testdata::{app_showing, batch_at, fill_store, info_32_modules};

fn app_32() -> GuiApp {
    app_showing(info_32_modules())
}

/// Measures (and prints) the CPU time of a full frame — egui pass plus tessellation — with every
/// ring of 32 modules full. A measurement, not a timed assertion: the number goes to the report.
#[test]
fn frame_time_with_32_full_modules_is_measured() {
    let ctx = egui::Context::default();
    for selection in [ModuleSelection::All, ModuleSelection::One(7)] {
        let mut app = app_32();
        fill_store(&mut app.store, 32, 200.0, 1000.0);
        app.selection = selection;
        let mut times_ms = Vec::new();
        let mut primitives = 0;
        for k in 0..40 {
            // Keep streaming while drawing: 5 new display samples per module per frame.
            for i in 0..5 {
                let t = app.store.latest_t_s + 0.005 * f64::from(i + 1);
                let b = batch_at(&app.store, 32, t, 1000.0);
                app.store.ingest(b);
            }
            let start = Instant::now();
            primitives = frame(&ctx, &mut app, [1600.0, 900.0]);
            if k >= 5 {
                times_ms.push(start.elapsed().as_secs_f64() * 1000.0);
            }
        }
        let stats = FrameTimes::of(&times_ms).expect("frames measured");
        println!(
            "frame time ({selection:?}, 32 modules, synthetic display data, rings full, dev profile): {stats}"
        );
        // The frame really drew the plots and the chain view.
        assert!(
            primitives > 10,
            "only {primitives} clipped primitives were produced"
        );
    }
}

/// An hour of streaming at 1 kHz decimated to 200 Hz is 720 000 display samples per module;
/// feeding several times the ring capacity shows every buffer stays at its cap.
#[test]
fn history_stays_bounded_over_long_streaming() {
    let mut app = app_32();
    let cap = app.store.module_capacity();
    let capacity_total = app.store.total_capacity();
    for k in 0..(cap * 5) {
        let b = batch_at(&app.store, 32, k as f64 / 200.0, 1000.0);
        app.store.ingest(b);
        if k % 997 == 0 {
            assert!(app.store.total_len() <= capacity_total);
        }
    }
    for (id, ring) in app.store.modules.iter().enumerate() {
        assert_eq!(ring.len(), ring.capacity(), "module {id} ring");
    }
    for j in &app.store.joints {
        assert_eq!(j.samples.len(), j.samples.capacity(), "joint {}", j.name);
    }
    assert_eq!(app.store.total_len(), capacity_total);
    assert_eq!(app.store.samples_received, (cap * 5 * 32) as u64);
    // Oldest data was dropped, newest kept.
    let newest = app.store.modules[0]
        .last()
        .map(|f| f.t_s)
        .unwrap_or_default();
    assert!((newest - (cap * 5 - 1) as f64 / 200.0).abs() < 1e-9);
}
