//! One replay of the `io/replay` workload (32 modules at 1 kHz, CSV estimates), for profilers:
//! `valgrind --tool=callgrind --toggle-collect='imu_benches::run_replay*' \
//!     target/release/examples/replay_profile [SECONDS]` counts the instructions of the replay
//! alone, a load-independent complement to the criterion time. `replay_profile SECONDS OUT.csv`
//! writes the estimates to `OUT.csv` instead of discarding them (to check that a change to the
//! hot path leaves them byte for byte); `replay_profile SECONDS - MODULES` replays `MODULES`
//! modules instead of 32 (`io/replay_fits_l1` is `replay_profile 4 - 8`).
//!
//! `replay_profile SECONDS - MODULES REPEATS` replays the same capture `REPEATS` times, each
//! into a new session, and prints the fastest, the 10th percentile and the median time: on a
//! shared machine whose speed changes from one second to the next, the low percentiles of two
//! builds run one after the other compare them where a mean does not (costs that are not
//! instructions, such as mispredicted branches, show there and not in callgrind's count).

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
    let repeats: usize = match args.next() {
        Some(a) => a
            .parse()
            .ok()
            .filter(|&r| r >= 1)
            .ok_or_else(|| anyhow::anyhow!("REPEATS {a:?}: a count of at least 1"))?,
        None => 1,
    };
    if repeats > 1 && out.is_some() {
        anyhow::bail!("REPEATS needs `-` for OUT.csv: the estimates of one replay are the same");
    }
    let capture = imu_benches::serial_capture(modules, 1000.0, seconds);
    let mut took_ms = Vec::with_capacity(repeats);
    let mut rows = 0;
    for _ in 0..repeats {
        let chunks = imu_benches::capture_chunks(&capture);
        let mut session = imu_benches::replay_session()?;
        if let Some(path) = &out {
            let file = std::fs::File::create(path).map_err(|e| anyhow::anyhow!("{path}: {e}"))?;
            session.set_csv_output(Box::new(std::io::BufWriter::new(file)))?;
        }
        let start = std::time::Instant::now();
        rows = imu_benches::run_replay(session, chunks)?;
        took_ms.push(start.elapsed().as_secs_f64() * 1e3);
    }
    let real_time = |ms: f64| f64::from(seconds) * 1e3 / ms;
    if repeats == 1 {
        println!(
            "replayed {seconds} s of {modules} modules at 1 kHz: {rows} rows in {:.1} ms ({:.0}x \
             real time; one run, not a benchmark: criterion io/replay is the measurement)",
            took_ms[0],
            real_time(took_ms[0])
        );
    } else {
        took_ms.sort_by(f64::total_cmp);
        let (min, p10, median) = (took_ms[0], took_ms[repeats / 10], took_ms[repeats / 2]);
        println!(
            "replayed {seconds} s of {modules} modules at 1 kHz {repeats} times, {rows} rows \
             each: fastest {min:.3} ms ({:.0}x real time), 10th percentile {p10:.3} ms ({:.0}x), \
             median {median:.3} ms ({:.0}x)",
            real_time(min),
            real_time(p10),
            real_time(median)
        );
    }
    Ok(())
}
