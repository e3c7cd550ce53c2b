//! One replay of the `io/replay` workload (32 modules at 1 kHz, CSV estimates), for profilers:
//! `valgrind --tool=callgrind --toggle-collect='imu_benches::run_replay*' \
//!     target/release/examples/replay_profile [SECONDS]` counts the instructions of the replay
//! alone, a load-independent complement to the criterion time. `replay_profile SECONDS OUT.csv`
//! writes the estimates to `OUT.csv` instead of discarding them (to check that a change to the
//! hot path leaves them byte for byte); `replay_profile SECONDS - MODULES` replays `MODULES`
//! modules instead of 32 (`io/replay_fits_l1` is `replay_profile 4 - 8`).

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let seconds: f32 = match args.next() {
        Some(a) => a
            .parse()
            .map_err(|e| anyhow::anyhow!("SECONDS {a:?}: {e}"))?,
        None => 1.0,
    };
    let out = args.next().filter(|p| p != "-");
    let modules: u8 = match args.next() {
        Some(a) => a
            .parse()
            .ok()
            .filter(|m| (1..=32).contains(m))
            .ok_or_else(|| anyhow::anyhow!("MODULES {a:?}: a count from 1 to 32"))?,
        None => 32,
    };
    let capture = imu_benches::serial_capture(modules, 1000.0, seconds);
    let chunks = imu_benches::capture_chunks(&capture);
    let mut session = imu_benches::replay_session()?;
    if let Some(path) = out {
        let file = std::fs::File::create(&path).map_err(|e| anyhow::anyhow!("{path}: {e}"))?;
        session.set_csv_output(Box::new(std::io::BufWriter::new(file)))?;
    }
    let start = std::time::Instant::now();
    let rows = imu_benches::run_replay(session, chunks)?;
    let took_s = start.elapsed().as_secs_f64();
    println!(
        "replayed {seconds} s of {modules} modules at 1 kHz: {rows} rows in {:.1} ms ({:.0}x real \
         time; one run, not a benchmark: criterion io/replay is the measurement)",
        took_s * 1e3,
        f64::from(seconds) / took_s
    );
    Ok(())
}
