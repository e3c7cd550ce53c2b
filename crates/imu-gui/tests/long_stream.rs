//! A long stream through the real pipeline at full speed: the history stays at its cap, and the
//! process's resident memory (printed, not asserted: the allocator and the OS decide RSS) stays
//! flat once the rings are full.

mod common;

use common::{connect_sim, harness, step_until};

fn rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

#[test]
fn history_stays_capped_over_a_long_simulated_stream() {
    let mut h = harness();
    connect_sim(&mut h, "rest", 10);
    // 50× real time: the 60 s scenario takes about a second, with frames drawn all along.
    h.state_mut().set_speed(imu_gui::Speed::Factor(50.0));
    let cap = h.state().store.module_capacity();
    // Rings fill after cap / 200 Hz ≈ 20 s of stream.
    step_until(&mut h, 120.0, "full rings", true, |a| {
        a.store
            .active_modules()
            .iter()
            .all(|m| a.store.modules[usize::from(*m)].len() == cap)
            && a.store.latest_t_s > 25.0
    });
    let rss_full = rss_kib();
    let received_full = h.state().store.samples_received;
    step_until(&mut h, 180.0, "the end of the 60 s scenario", true, |a| {
        a.ended
    });
    let rss_end = rss_kib();
    let app = h.state();
    assert!(
        app.store.samples_received > received_full,
        "streaming went on"
    );
    for m in app.store.active_modules() {
        assert_eq!(
            app.store.modules[usize::from(m)].len(),
            cap,
            "module {m} ring is at its cap"
        );
    }
    assert!(app.store.total_len() <= app.store.total_capacity());
    println!(
        "long stream: {} display samples received, {} held (cap {}), RSS {rss_full:?} KiB with full rings -> {rss_end:?} KiB at the end",
        app.store.samples_received,
        app.store.total_len(),
        app.store.total_capacity()
    );
}
