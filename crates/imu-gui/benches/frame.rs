//! Frame time of the dashboard with 32 modules streaming at 1 kHz (decimated to the 200 Hz
//! display rate by the worker), every ring buffer full: the worst case the UI thread draws.
//!
//! One iteration = one egui pass of the whole window (panels, plots, chain view) plus
//! tessellation into meshes, i.e. all CPU work of a frame except the GPU upload.
//! Names: `gui/frame/32_modules_overview` (all modules in one plot) and
//! `gui/frame/32_modules_one` (one module's detail plots).

use criterion::{Criterion, criterion_group, criterion_main};
use imu_gui::app::{GuiApp, ModuleSelection};
use imu_gui::headless;
use imu_gui::testdata::{app_showing, fill_store, info_32_modules};

fn app() -> GuiApp {
    let mut app = app_showing(info_32_modules());
    fill_store(&mut app.store, 32, 200.0, 1000.0);
    app
}

fn frame(c: &mut Criterion) {
    let ctx = egui::Context::default();
    for (name, selection) in [
        ("32_modules_overview", ModuleSelection::All),
        ("32_modules_one", ModuleSelection::One(5)),
    ] {
        let mut app = app();
        app.selection = selection;
        // Warm up fonts and layout caches.
        for _ in 0..3 {
            headless::frame(&ctx, &mut app, [1600.0, 900.0]);
        }
        c.bench_function(&format!("gui/frame/{name}"), |b| {
            b.iter(|| headless::frame(&ctx, &mut app, [1600.0, 900.0]));
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(4));
    targets = frame
}
criterion_main!(benches);
