//! Opening a recording can take a while: its magnetometers are calibrated from the whole file
//! before playback starts. The app shows how far that pass has got, with a button that stops
//! it, and a source asked for meanwhile is opened next.

mod common;

use std::sync::Mutex;
use std::sync::mpsc;

use common::{errors, fixture, step_until};
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use imu_gui::GuiApp;
use imu_gui::backend::{ConnectRequest, FeedError, Level, Opening, SourceSpec};

fn request(source: SourceSpec) -> ConnectRequest {
    ConnectRequest {
        source,
        chain: None,
        calibration: None,
        mag_heading: false,
    }
}

/// What the test lets the scripted opener do next: report a fraction, or open for real.
enum Step {
    Report(f32),
    Open,
}

/// An app whose opener reports the progress the test sends it, one step at a time, then opens
/// the source with the real opener (a first pass whose length the test controls).
fn scripted() -> (Harness<'static, GuiApp>, mpsc::Sender<Step>) {
    let (tx, rx) = mpsc::channel::<Step>();
    let rx = Mutex::new(rx);
    let app = GuiApp::with_opener(Box::new(move |req, progress| {
        let rx = rx.lock().expect("one opening at a time");
        loop {
            match rx.recv() {
                Ok(Step::Report(f)) => {
                    let go_on = progress(Opening {
                        what: "scripted first pass".into(),
                        fraction: Some(f),
                        stream_s: f64::from(f) * 100.0,
                    });
                    if !go_on {
                        return Err(FeedError::fatal("the scripted opening was stopped"));
                    }
                }
                Ok(Step::Open) => return imu_gui::sources::open(req, &mut |_| true),
                Err(_) => return Err(FeedError::fatal("the test ended")),
            }
        }
    }));
    let h = Harness::builder()
        .with_size(egui::vec2(1600.0, 1000.0))
        .with_max_steps(10_000)
        .build_ui_state(|ui, app: &mut GuiApp| app.ui(ui, None), app);
    (h, tx)
}

/// Sends a report and waits until the app shows it (reports closer together than 100 ms are
/// merged, so the next one is sent only after that).
fn report(h: &mut Harness<'static, GuiApp>, tx: &mpsc::Sender<Step>, f: f32) {
    std::thread::sleep(std::time::Duration::from_millis(150));
    tx.send(Step::Report(f)).unwrap();
    step_until(h, 30.0, &format!("the progress {f}"), true, |a| {
        a.opening.as_ref().and_then(|o| o.fraction) == Some(f)
    });
    h.step();
}

#[test]
fn a_long_opening_shows_its_progress_and_can_be_stopped() {
    let (mut h, tx) = scripted();
    let recording = fixture("sim-imu9-random.csv");
    h.state_mut()
        .connect(request(SourceSpec::Replay { path: recording }));
    report(&mut h, &tx, 0.25);
    assert!(h.query_by_label_contains("scripted first pass").is_some());
    assert!(
        h.query_by_label_contains("25").is_some(),
        "the bar shows 25 %"
    );
    report(&mut h, &tx, 0.5);
    assert!(
        h.query_by_label_contains("50").is_some(),
        "the bar shows 50 %"
    );
    assert!(
        h.query_by_label("Connect").is_none(),
        "no second Connect meanwhile"
    );

    // Stop: the opener's next report is told to stop, and nothing is connected.
    h.get_by_label("Stop").click();
    h.step();
    std::thread::sleep(std::time::Duration::from_millis(50));
    tx.send(Step::Report(0.75)).unwrap();
    step_until(&mut h, 30.0, "the opening to stop", true, |a| {
        a.opening.is_none()
            && a.notices
                .iter()
                .any(|n| n.text.starts_with("Stopped opening"))
    });
    assert!(h.state().connected.is_none());
    assert!(errors(h.state()).is_empty(), "{:?}", h.state().notices);
    assert!(
        h.state()
            .notices
            .iter()
            .any(|n| n.level == Level::Info && n.text.contains("sim-imu9-random.csv")),
        "{:?}",
        h.state().notices
    );
    h.step();
    assert!(h.query_by_label("Connect").is_some());
    assert!(h.query_by_label("Stop").is_none());
}

#[test]
fn a_source_asked_for_while_another_opens_is_opened_next() {
    let (mut h, tx) = scripted();
    let first = fixture("sim-imu9-random.csv");
    h.state_mut()
        .connect(request(SourceSpec::Replay { path: first }));
    report(&mut h, &tx, 0.1);
    let second = fixture("sim-human-arm.csv");
    h.state_mut().connect(request(SourceSpec::Replay {
        path: second.clone(),
    }));
    // The first opening hears of the new request at its next report and stops...
    std::thread::sleep(std::time::Duration::from_millis(50));
    tx.send(Step::Report(0.2)).unwrap();
    // ...and the second runs to the end.
    report(&mut h, &tx, 0.9);
    tx.send(Step::Open).unwrap();
    step_until(&mut h, 60.0, "the second recording", true, |a| {
        a.connected.is_some() && a.store.samples_received > 0
    });
    let label = &h.state().connected.as_ref().unwrap().label;
    assert!(label.contains("sim-human-arm.csv"), "{label}");
    assert!(h.state().opening.is_none());
    assert!(
        h.state()
            .notices
            .iter()
            .any(|n| n.text.starts_with("Stopped opening") && n.text.contains("sim-imu9-random")),
        "{:?}",
        h.state().notices
    );
}

/// The real opener's first pass over a 9-axis recording reports the fraction of the file read,
/// rising to the end, and stops when told to.
#[test]
fn the_magnetometer_pass_reports_the_file_read_and_stops_when_told() {
    let req = request(SourceSpec::Replay {
        path: fixture("real_broad_06_fast_rotation.csv.gz"),
    });
    let mut seen: Vec<Opening> = Vec::new();
    let feed = imu_gui::sources::open(&req, &mut |o| {
        seen.push(o);
        true
    });
    assert!(feed.is_ok(), "{:?}", feed.err());
    assert!(seen.len() > 3, "{} reports", seen.len());
    assert!(seen[0].what.contains("magnetometers"), "{}", seen[0].what);
    let fractions: Vec<f32> = seen
        .iter()
        .map(|o| o.fraction.expect("a known size"))
        .collect();
    assert!(fractions.windows(2).all(|w| w[0] <= w[1]), "{fractions:?}");
    assert!(fractions[0] < 0.5, "{fractions:?}");
    assert_eq!(*fractions.last().unwrap(), 1.0, "{fractions:?}");
    let last_s = seen.last().unwrap().stream_s;
    assert!((20.0..30.0).contains(&last_s), "the 24 s excerpt: {last_s}");

    let mut calls = 0;
    let stopped = imu_gui::sources::open(&req, &mut |_| {
        calls += 1;
        false
    });
    let Err(e) = stopped else {
        panic!("an opening told to stop must not connect")
    };
    assert_eq!(calls, 1);
    assert!(e.message.contains("was stopped"), "{}", e.message);
}
