//! The app driven headless through its widgets (egui_kittest): choose the simulator, see
//! values arrive, start and stop an MCAP recording, read the file back with the mcap crate.

mod common;

use common::{connect_sim, disconnect, harness, record_for, stop_recording, temp_dir};
use egui_kittest::kittest::Queryable;

#[test]
fn simulator_values_arrive_and_recording_is_valid_mcap() {
    let dir = temp_dir("kittest-sim");
    let out = dir.join("session.mcap");

    let mut h = harness();
    // Choose the simulator and a scenario with a chain.
    connect_sim(&mut h, "fanuc-exp1", 200);
    let app = h.state();
    assert!(app.connected.is_some());
    assert!(
        !app.store.active_modules().is_empty(),
        "no module shows data"
    );
    assert!(
        !app.store.joints.is_empty(),
        "the scenario's chain has joints"
    );
    assert!(
        app.store.joints.iter().all(|j| !j.samples.is_empty()),
        "joint angles arrive"
    );
    assert!(app.store.pose.is_some(), "the chain pose arrives");
    // The status bar shows the count.
    let label = format!("samples: {}", h.state().store.samples_received);
    h.step();
    assert!(
        h.query_by_label_contains("samples: ").is_some(),
        "status bar shows {label}"
    );

    // Record through the UI.
    record_for(&mut h, &out, 1.0);
    stop_recording(&mut h);
    assert!(
        h.query_by_label_contains("Recording saved").is_some() || !h.state().notices.is_empty()
    );

    // The file is valid MCAP: summary, channels, messages, all readable.
    let bytes = std::fs::read(&out).unwrap();
    let summary = mcap::Summary::read(&bytes)
        .expect("valid MCAP summary")
        .expect("summary present");
    assert!(!summary.channels.is_empty(), "no channels");
    let topics: Vec<String> = summary.channels.values().map(|c| c.topic.clone()).collect();
    let mut n = 0usize;
    for msg in mcap::MessageStream::new(&bytes).expect("MCAP message stream") {
        let msg = msg.expect("readable message");
        assert!(!msg.data.is_empty() || msg.channel.topic.starts_with("/raw"));
        n += 1;
    }
    assert!(
        n > 100,
        "only {n} messages in {} (topics {topics:?})",
        out.display()
    );
    assert!(topics.iter().any(|t| t == "/joints"), "topics {topics:?}");
    println!(
        "recorded {n} messages on {} topics, {} bytes",
        topics.len(),
        bytes.len()
    );

    disconnect(&mut h);
    let _ = std::fs::remove_dir_all(&dir);
}
