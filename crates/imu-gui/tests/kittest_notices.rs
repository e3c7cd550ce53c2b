//! Long messages wrap inside the central panel: they are read whole and never push the plots
//! under the right panel.

mod common;

use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use imu_gui::GuiApp;
use imu_gui::backend::{Level, Notice};

#[test]
fn a_long_error_wraps_within_the_central_panel() {
    let mut h = Harness::builder()
        .with_size(egui::vec2(1280.0, 800.0))
        .build_ui_state(|ui, app: &mut GuiApp| app.ui(ui, None), GuiApp::default());
    h.run();
    let text = format!(
        "Cannot start recording: {}: cannot create: the directory /nonexistent/dir does not \
         exist. Choose a file in a directory that exists, then press Start recording again.",
        "/nonexistent/dir/x.mcap"
    );
    h.state_mut().notices.push(Notice {
        level: Level::Error,
        text: text.clone(),
    });
    h.run();
    let notice = h.get_by_label(&format!("error: {text}")).rect();
    let right_panel = h.get_by_label("Chain pose").rect();
    assert!(
        notice.right() < right_panel.left(),
        "the notice ({notice:?}) runs under the right panel (from x = {})",
        right_panel.left()
    );
    assert!(
        notice.height() > 1.5 * egui::TextStyle::Body.resolve(&egui::Style::default()).size,
        "the notice is not wrapped: {notice:?}"
    );
}
