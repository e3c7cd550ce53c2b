//! The native window: eframe set-up, command-line start-up actions, screenshot and quit timers.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context as _, anyhow};

use crate::app::GuiApp;
use crate::backend::Command;
use crate::cli::Args;

/// Opens the window and runs until it is closed (or `--quit` / `--screenshot` ends it).
pub fn run(args: Args) -> anyhow::Result<()> {
    let size = [
        args.size.first().copied().unwrap_or(1600.0),
        args.size.get(1).copied().unwrap_or(900.0),
    ];
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("imu-gui")
            .with_inner_size(size),
        ..Default::default()
    };
    let error: Arc<Mutex<Option<anyhow::Error>>> = Arc::new(Mutex::new(None));
    let error_slot = Arc::clone(&error);
    eframe::run_native(
        "imu-gui",
        options,
        Box::new(move |_cc| {
            let mut app = GuiApp::default();
            if let Some(m) = args.module {
                app.selection = crate::app::ModuleSelection::One(m);
            }
            if let Some(req) = args.request() {
                app.connect(req);
                app.set_speed(args.speed);
                if let Some(path) = &args.record {
                    app.start_recording(path.clone());
                }
            }
            Ok(Box::new(Window {
                app,
                args,
                started: Instant::now(),
                shot: None,
                error: error_slot,
            }))
        }),
    )
    .map_err(|e| anyhow!("cannot open the window: {e}"))?;
    let err = error
        .lock()
        .map_err(|_| anyhow!("screenshot thread panicked"))?
        .take();
    match err {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// Where the screenshot callback leaves its outcome.
type ShotResult = Arc<Mutex<Option<anyhow::Result<()>>>>;

/// Screenshot request state.
enum Shot {
    Requested,
    Saved,
}

struct Window {
    app: GuiApp,
    args: Args,
    started: Instant,
    shot: Option<(Shot, ShotResult)>,
    error: Arc<Mutex<Option<anyhow::Error>>>,
}

impl eframe::App for Window {
    fn logic(&mut self, ctx: &egui::Context, frame: &mut eframe::Frame) {
        eframe::App::logic(&mut self.app, ctx, frame);
    }

    fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
        eframe::App::ui(&mut self.app, ui, frame);
        let ctx = ui.ctx().clone();
        // The parser bounds `--after-s`; a value set otherwise never panics here: NaN and
        // negative values wait for nothing, one too long for a `Duration` for ever.
        let wait = Duration::try_from_secs_f64(self.args.after_s.max(0.0)).unwrap_or(Duration::MAX);
        let due = self.started.elapsed() >= wait;
        if let Some(path) = self.args.screenshot.clone() {
            match &mut self.shot {
                None if due => {
                    let done: ShotResult = Arc::new(Mutex::new(None));
                    let slot = Arc::clone(&done);
                    let repaint = ctx.clone();
                    ctx.request_screenshot(move |image| {
                        let result = save_png(&path, &image);
                        if let Ok(mut s) = slot.lock() {
                            *s = Some(result);
                        }
                        repaint.request_repaint();
                    });
                    self.shot = Some((Shot::Requested, done));
                }
                Some((state @ Shot::Requested, done)) => {
                    let result = done.lock().ok().and_then(|mut d| d.take());
                    if let Some(result) = result {
                        if let Err(e) = result {
                            if let Ok(mut slot) = self.error.lock() {
                                *slot = Some(e);
                            }
                        }
                        *state = Shot::Saved;
                        ctx.send_viewport_cmd(egui::ViewportCommand::Close);
                    }
                    ctx.request_repaint();
                }
                _ => {}
            }
        } else if self.args.quit && due {
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
        }
    }

    fn on_exit(&mut self, _gl: Option<&eframe::glow::Context>) {
        // Finish a running recording so the file is complete.
        self.app.shutdown();
        if self.args.screenshot.is_some() || self.args.quit {
            // Events the worker sent since the last frame (an opening that failed just now).
            self.app.drain();
            if let Some(why) = smoke_failure(&self.args, &self.app) {
                if let Ok(mut slot) = self.error.lock() {
                    // A failed screenshot is reported too, after the source's error.
                    let e = match slot.take() {
                        Some(shot) => anyhow!("{why:#}; and {shot:#}"),
                        None => why,
                    };
                    *slot = Some(e);
                }
            }
            // Smoke runs report what the window achieved.
            let s = &self.app.frame_stats;
            let fps = if s.interval_ms > 0.0 {
                1000.0 / s.interval_ms
            } else {
                0.0
            };
            println!(
                "imu-gui frame stats: build {:.2} ms (worst in the last second {:.2} ms), eframe cpu {} ms, interval {:.1} ms = {fps:.0} fps, {} samples shown",
                s.build_ms,
                s.worst_ms,
                s.cpu_ms.map_or("n/a".to_string(), |c| format!("{c:.2}")),
                s.interval_ms,
                self.app.store.samples_received
            );
        }
    }
}

/// Why a `--quit` / `--screenshot` run failed although the window worked: the source the
/// options named could not be opened, closed with an error, or was not connected yet when the
/// run ended (still in its first pass over a recording, say).
fn smoke_failure(args: &Args, app: &GuiApp) -> Option<anyhow::Error> {
    let req = args.request()?;
    if let Some(why) = &app.source_error {
        return Some(anyhow!("{why}"));
    }
    if app.connected.is_some() {
        return None;
    }
    let doing = app
        .opening
        .as_ref()
        .map_or(String::new(), |o| format!(" (still {})", o.what));
    Some(anyhow!(
        "{} was not connected yet when the run ended after {} s{doing}; give --after-s more time",
        req.source.label(),
        args.after_s
    ))
}

/// Writes an RGBA image as PNG.
pub fn save_png(path: &PathBuf, image: &egui::ColorImage) -> anyhow::Result<()> {
    let file =
        std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let [w, h] = image.size;
    let mut enc = png::Encoder::new(
        std::io::BufWriter::new(file),
        u32::try_from(w).context("image too wide")?,
        u32::try_from(h).context("image too tall")?,
    );
    enc.set_color(png::ColorType::Rgba);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc
        .write_header()
        .with_context(|| format!("cannot write {}", path.display()))?;
    let bytes: Vec<u8> = image
        .pixels
        .iter()
        .flat_map(|c| c.to_srgba_unmultiplied())
        .collect();
    writer
        .write_image_data(&bytes)
        .with_context(|| format!("cannot write {}", path.display()))?;
    writer
        .finish()
        .with_context(|| format!("cannot finish {}", path.display()))?;
    Ok(())
}

impl GuiApp {
    /// Stops the worker: a running recording is finished and closed first.
    pub fn shutdown(&mut self) {
        self.send(Command::Shutdown);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    /// A run that ends before its source is connected is a failure, named; without a source
    /// to open there is nothing to fail.
    #[test]
    fn a_source_not_connected_by_the_end_fails_the_run() {
        let args = Args::try_parse_from(["imu-gui", "--replay", "x.mcap", "--quit"]).unwrap();
        let mut app = GuiApp::default();
        app.opening = Some(crate::backend::Opening {
            what: "estimating the hinge axes of recording x.mcap".into(),
            fraction: Some(0.5),
            stream_s: 3.0,
        });
        let e = smoke_failure(&args, &app).expect("a failure").to_string();
        assert!(
            e.contains("x.mcap was not connected yet")
                && e.contains("still estimating the hinge axes")
                && e.contains("--after-s"),
            "{e}"
        );
        let none = Args::try_parse_from(["imu-gui", "--quit"]).unwrap();
        assert!(smoke_failure(&none, &app).is_none());
    }
}
