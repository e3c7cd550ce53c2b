//! Resident memory of the real dashboard over a long recording played at full speed through
//! the real worker (imu-io's session) with frames drawn at 60 Hz: the display history lives in
//! fixed-capacity rings, so RSS must stay flat however long the stream runs.
//!
//! ```text
//! imu-cli simulate --scenario human-arm --seconds 3600 --out /tmp/hour.bin
//! cargo run --release -p imu-gui --example long_rss -- /tmp/hour.bin
//! ```
//! Prints the process's `VmRSS` every 5 minutes of stream time, and the growth from the first
//! sample taken with full rings to the end.

use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use imu_gui::app::GuiApp;
use imu_gui::backend::{ConnectRequest, Level, SourceSpec, Speed};
use imu_gui::headless::frame;

/// Stream time between RSS samples, seconds.
const EVERY_S: f64 = 300.0;

fn rss_kib() -> anyhow::Result<u64> {
    let status = std::fs::read_to_string("/proc/self/status").context("read /proc/self/status")?;
    status
        .lines()
        .find(|l| l.starts_with("VmRSS:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
        .context("no VmRSS line in /proc/self/status")
}

fn main() -> anyhow::Result<()> {
    let path = std::env::args()
        .nth(1)
        .context("usage: long_rss RECORDING (see the example's doc for how to make one)")?;
    let ctx = egui::Context::default();
    let mut app = GuiApp::default();
    app.connect(ConnectRequest {
        source: SourceSpec::Replay { path: path.into() },
        chain: None,
        calibration: None,
        mag_heading: false,
    });
    app.set_speed(Speed::Max);
    let start = Instant::now();
    let mut next_sample_s = 0.0;
    let mut first_full: Option<u64> = None;
    let mut last = 0;
    while !app.ended {
        frame(&ctx, &mut app, [1600.0, 900.0]);
        if let Some(e) = app.notices.iter().find(|n| n.level == Level::Error) {
            bail!("the recording failed: {}", e.text);
        }
        let t = app.store.latest_t_s;
        if t >= next_sample_s {
            let rss = rss_kib()?;
            let full = app.store.total_len() == app.store.total_capacity()
                || app.store.active_modules().iter().all(|m| {
                    app.store.modules[usize::from(*m)].len() == app.store.module_capacity()
                });
            if full && first_full.is_none() && t > 0.0 {
                first_full = Some(rss);
            }
            println!(
                "stream {t:7.0} s  wall {:6.1} s  RSS {rss} KiB  display samples held {} of {}",
                start.elapsed().as_secs_f64(),
                app.store.total_len(),
                app.store.total_capacity()
            );
            last = rss;
            next_sample_s = (t / EVERY_S).floor() * EVERY_S + EVERY_S;
        }
        std::thread::sleep(Duration::from_millis(16));
    }
    let end = rss_kib()?;
    last = last.max(end);
    println!(
        "end of stream at {:.0} s after {:.1} s: RSS {end} KiB; with full rings it was {:?} KiB (peak sample {last} KiB), {} display samples received",
        app.store.latest_t_s,
        start.elapsed().as_secs_f64(),
        first_full,
        app.store.samples_received
    );
    for n in &app.notices {
        println!("notice: {}", n.text);
    }
    app.shutdown();
    Ok(())
}
