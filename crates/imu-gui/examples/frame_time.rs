//! Frame time of the real dashboard fed by a real 32-module, 1 kHz source through the real
//! background worker (imu-io's session: decode, pipeline, tracker) — not synthetic display data.
//!
//! ```text
//! cargo run -p imu-gui --example frame_time [-- --seconds S] [-- --replay FILE]
//! ```
//! The source is the simulator's `chain32` scenario (32 modules at 1 kHz on a 32-link chain of
//! hinges, 30 s, as master serial frames through the same decode path as a serial port);
//! `--replay` plays a recording instead. Twice — with the overview of all modules, then with one module's
//! detail plots — the source is connected and runs at full speed until every module's history
//! ring is full (the worst case to draw), then at 1× real time for up to `S` seconds (default
//! 10; less when the stream ends first), frames drawn at 60 Hz throughout. Printed per phase:
//! frame time (UI build + tessellation, the CPU work of a frame except the GPU upload), frames
//! drawn per second, and how far the stream moved per wall second (1.0 = the worker keeps real
//! time).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use imu_gui::app::{GuiApp, ModuleSelection};
use imu_gui::backend::{ConnectRequest, Level, SourceSpec, Speed};
use imu_gui::headless::{FrameTimes, frame};

/// Display frame period (a 60 Hz screen).
const FRAME_PERIOD: Duration = Duration::from_micros(16_667);
/// Window size, logical pixels.
const SIZE_PX: [f32; 2] = [1600.0, 900.0];

fn main() -> anyhow::Result<()> {
    let mut seconds = 10.0;
    let mut replay: Option<PathBuf> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--seconds" => {
                seconds = args
                    .next()
                    .context("--seconds needs a value")?
                    .parse()
                    .context("--seconds: not a number")?;
            }
            "--replay" => replay = Some(args.next().context("--replay needs a file")?.into()),
            other => bail!("unknown argument {other:?} (expected --seconds S or --replay FILE)"),
        }
    }
    let (source, what) = match replay {
        Some(path) => {
            let what = format!("recording {}", path.display());
            (SourceSpec::Replay { path }, what)
        }
        None => (
            SourceSpec::Sim {
                scenario: "chain32".into(),
                seed: 1,
            },
            "simulator scenario chain32 (32 modules at 1 kHz, 31 hinges)".to_string(),
        ),
    };
    println!("source: {what}");

    let ctx = egui::Context::default();
    for (name, selection) in [
        ("overview of 32 modules", ModuleSelection::All),
        ("module 5 detail plots", ModuleSelection::One(5)),
    ] {
        // A fresh connection per phase: the stream must last for the fill and the measurement.
        let mut app = GuiApp::default();
        app.selection = selection;
        app.connect(ConnectRequest {
            source: source.clone(),
            chain: None,
            calibration: None,
            mag_heading: false,
        });
        app.set_speed(Speed::Max);
        let fill = run_frames(&ctx, &mut app, f64::INFINITY, |a| {
            let cap = a.store.module_capacity();
            let active = a.store.active_modules();
            active.len() >= 32
                && active
                    .iter()
                    .all(|m| a.store.modules[usize::from(*m)].len() == cap)
        })?;
        println!(
            "{name}, while the rings fill at full speed: {}; stream at {:.1} s, {} modules, {} joints, {} display samples held, {} meshes per frame",
            fill.stats,
            app.store.latest_t_s,
            app.store.active_modules().len(),
            app.store.joints.len(),
            app.store.total_len(),
            fill.meshes
        );
        app.set_speed(Speed::Factor(1.0));
        let real = run_frames(&ctx, &mut app, seconds, |_| false)?;
        println!(
            "{name}, rings full, 1x real time: {}; {:.1} frames/s drawn at a 60 Hz target; stream advanced {:.2} s per wall second over {:.1} s{}",
            real.stats,
            real.frames_per_s,
            real.stream_per_wall_s,
            real.wall_s,
            if app
                .notices
                .iter()
                .any(|n| n.text.contains("display is falling behind"))
            {
                " (the display skipped batches)"
            } else {
                ""
            }
        );
        app.shutdown();
    }
    Ok(())
}

/// What [`run_frames`] measured.
struct Phase {
    stats: FrameTimes,
    frames_per_s: f64,
    stream_per_wall_s: f64,
    wall_s: f64,
    /// Clipped primitives of the last frame.
    meshes: usize,
}

/// Draws frames at 60 Hz until `done`, `seconds` of wall time or the end of the stream.
fn run_frames(
    ctx: &egui::Context,
    app: &mut GuiApp,
    seconds: f64,
    done: impl Fn(&GuiApp) -> bool,
) -> anyhow::Result<Phase> {
    let t0_stream = app.store.latest_t_s;
    let start = Instant::now();
    let mut next = start;
    let mut times_ms = Vec::new();
    let mut meshes = 0;
    while !done(app) && start.elapsed().as_secs_f64() < seconds && !app.ended {
        let t = Instant::now();
        meshes = frame(ctx, app, SIZE_PX);
        times_ms.push(t.elapsed().as_secs_f64() * 1000.0);
        if let Some(e) = app.notices.iter().find(|n| n.level == Level::Error) {
            bail!("the source failed: {}", e.text);
        }
        if start.elapsed() > Duration::from_secs(600) {
            bail!(
                "no end after 10 minutes (stream at {:.1} s)",
                app.store.latest_t_s
            );
        }
        next += FRAME_PERIOD;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now;
        }
    }
    if !done(app) && seconds.is_infinite() {
        bail!(
            "the stream ended first ({} modules seen, stream at {:.1} s)",
            app.store.active_modules().len(),
            app.store.latest_t_s
        );
    }
    let wall_s = start.elapsed().as_secs_f64();
    Ok(Phase {
        stats: FrameTimes::of(&times_ms).context("no frame drawn")?,
        frames_per_s: times_ms.len() as f64 / wall_s,
        stream_per_wall_s: (app.store.latest_t_s - t0_stream) / wall_s,
        wall_s,
        meshes,
    })
}
