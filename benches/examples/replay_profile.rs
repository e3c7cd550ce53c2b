//! One replay of the `io/replay` workload (32 modules at 1 kHz, CSV estimates), for profilers:
//! `valgrind --tool=callgrind --toggle-collect='imu_benches::run_replay*' \
//!     target/release/examples/replay_profile [SECONDS]` counts the instructions of the replay
//! alone, a load-independent complement to the criterion time. `replay_profile SECONDS OUT.csv`
//! writes the estimates to `OUT.csv` instead of discarding them (to check that a change to the
//! hot path leaves them byte for byte).

fn main() -> anyhow::Result<()> {
    let seconds: f32 = match std::env::args().nth(1) {
        Some(a) => a
            .parse()
            .map_err(|e| anyhow::anyhow!("SECONDS {a:?}: {e}"))?,
        None => 1.0,
    };
    let capture = imu_benches::serial_capture(32, 1000.0, seconds);
    let chunks = capture.chunks(4096).map(<[u8]>::to_vec).collect();
    let mut session = imu_benches::replay_session()?;
    if let Some(path) = std::env::args().nth(2) {
        let file = std::fs::File::create(&path).map_err(|e| anyhow::anyhow!("{path}: {e}"))?;
        session.set_csv_output(Box::new(std::io::BufWriter::new(file)))?;
    }
    let start = std::time::Instant::now();
    let rows = imu_benches::run_replay(session, chunks)?;
    let took_s = start.elapsed().as_secs_f64();
    println!(
        "replayed {seconds} s of 32 modules at 1 kHz: {rows} rows in {:.1} ms ({:.0}x real time; \
         one run, not a benchmark: criterion io/replay is the measurement)",
        took_s * 1e3,
        f64::from(seconds) / took_s
    );
    Ok(())
}
