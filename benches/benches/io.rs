//! imu-io benchmarks (H6's runner and MCAP writer):
//! - `io/replay/32_modules_1khz_csv`: a 1 s serial capture of 32 modules at 1 kHz (H1's frame
//!   encoder) through `Session` (decode → 32 pipelines → 32 independent sensors in the Tracker →
//!   estimates CSV into `io::sink`). Real-time factor = 1 s / time per iteration
//!   (BENCHMARKS.md computes it; target ≥ 200×).
//! - `io/replay/32_links_chain_1khz_csv`: the same capture with the 32 modules as one hinge
//!   chain (`hinge_chain_toml`): the tracker's hinge joints, the chain composed for every row,
//!   31 joint angles per row.
//! - `io/replay_fits_l1/8_modules_1khz_4s_csv`: the same number of module-samples (32 000) as 8
//!   modules for 4 s, whose state (pipelines, filters, tracker, session) fits the L1 data cache
//!   where 32 modules' does not: its time per module-sample against `io/replay`'s shows how much
//!   of the replay is memory traffic rather than instructions.
//! - `io/mcap_write/*`: `McapSink` writing the same capture as raw serial chunks plus every
//!   module's SI sample as JSON messages; throughput = bytes of the finished file.

use std::hint::black_box;
use std::io::Write;

use criterion::measurement::WallTime;
use criterion::{
    BatchSize, BenchmarkGroup, Criterion, Throughput, criterion_group, criterion_main,
};
use imu_benches::{
    capture_chunks, moving_samples, replay_session, replay_session_with_chain, run_replay,
    serial_capture,
};
use imu_io::mcap_io::{McapOptions, McapSink};
use imu_io::session::Session;
use imu_io::sources::SourceEvent;

const MODULES: u8 = 32;
const RATE_HZ: f32 = 1000.0;
const SECONDS: f32 = 1.0;

fn session() -> Session {
    replay_session().expect("session")
}

/// Feeds `capture` through `s` as a file delivers it (`capture_chunks`), finishes it and
/// checks that it did the work a benchmark of it measures: every module discovered, a row per
/// time step.
fn check_replay(s: Session, capture: &[u8], what: &str) {
    check_replay_of(s, capture, MODULES, SECONDS, what);
}

/// [`check_replay`] of a capture of `modules` modules lasting `seconds`.
fn check_replay_of(mut s: Session, capture: &[u8], modules: u8, seconds: f32, what: &str) {
    for bytes in capture_chunks(capture) {
        s.feed(SourceEvent::SerialBytes { t_ns: None, bytes })
            .expect("feed");
    }
    s.finish().expect("finish");
    assert_eq!(
        s.sensor_names().len(),
        usize::from(modules),
        "{what}: all modules discovered"
    );
    assert!(
        s.rows() as f32 >= 0.9 * RATE_HZ * seconds,
        "{what}: rows written: {}",
        s.rows()
    );
}

fn replay(c: &mut Criterion) {
    let capture = serial_capture(MODULES, RATE_HZ, SECONDS);
    let chain_session = || replay_session_with_chain(usize::from(MODULES)).expect("chain session");
    // Check once that each run produces what it should, so the benchmark measures real work.
    check_replay(session(), &capture, "independent sensors");
    check_replay(chain_session(), &capture, "chain");
    let mut g = c.benchmark_group("io/replay");
    g.throughput(Throughput::Elements(
        (RATE_HZ * SECONDS) as u64 * u64::from(MODULES),
    ));
    bench_replay(&mut g, "32_modules_1khz_csv", session, &capture);
    // The same capture as one 32-link hinge chain: every row also composes the chain and
    // carries 31 joint angles.
    bench_replay(&mut g, "32_links_chain_1khz_csv", chain_session, &capture);
    g.finish();

    // The same module-samples from 8 modules for 4 s: a working set that fits the L1 cache.
    const SMALL_MODULES: u8 = 8;
    let small_seconds = SECONDS * f32::from(MODULES) / f32::from(SMALL_MODULES);
    let small = serial_capture(SMALL_MODULES, RATE_HZ, small_seconds);
    check_replay_of(session(), &small, SMALL_MODULES, small_seconds, "8 modules");
    let mut g = c.benchmark_group("io/replay_fits_l1");
    g.throughput(Throughput::Elements(
        (RATE_HZ * small_seconds) as u64 * u64::from(SMALL_MODULES),
    ));
    bench_replay(&mut g, "8_modules_1khz_4s_csv", session, &small);
    g.finish();
}

/// Benchmarks, as `name` in `g`, the replay of `capture` (read in `capture_chunks`) through a
/// new session from `session` each time; the session's setup is not timed.
fn bench_replay(
    g: &mut BenchmarkGroup<'_, WallTime>,
    name: &str,
    session: impl Fn() -> Session,
    capture: &[u8],
) {
    g.bench_function(name, |b| {
        b.iter_batched(
            || (session(), capture_chunks(capture)),
            |(s, chunks)| black_box(run_replay(s, chunks).expect("replay")),
            BatchSize::LargeInput,
        )
    });
}

fn write_mcap(path: &std::path::Path, capture: &[u8], samples: &[Vec<imu_core::ImuSample>]) -> u64 {
    let mut sink = McapSink::create(path, McapOptions::default()).expect("create mcap");
    let steps = samples[0].len();
    let per_step = capture.len().div_ceil(steps);
    for k in 0..steps {
        let t_ns = samples[0][k].t_us * 1000;
        let lo = (k * per_step).min(capture.len());
        let hi = ((k + 1) * per_step).min(capture.len());
        sink.write_serial_bytes(t_ns, &capture[lo..hi])
            .expect("raw bytes");
        for (m, s) in samples.iter().enumerate() {
            sink.write_sample(&format!("m{m}"), false, t_ns, &s[k])
                .expect("sample");
        }
    }
    sink.finish().expect("finish mcap");
    std::fs::metadata(path).expect("mcap written").len()
}

fn mcap(c: &mut Criterion) {
    let capture = serial_capture(MODULES, RATE_HZ, 0.25);
    let steps = (RATE_HZ * 0.25) as usize;
    let samples: Vec<_> = (0..MODULES)
        .map(|m| moving_samples(steps, RATE_HZ, f32::from(m) * 0.37))
        .collect();
    let dir = std::env::temp_dir().join(format!("imu-benches-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("bench.mcap");
    let bytes = write_mcap(&path, &capture, &samples);
    let mut g = c.benchmark_group("io/mcap_write");
    g.throughput(Throughput::Bytes(bytes));
    g.bench_function("32_modules_raw_and_samples", |b| {
        b.iter(|| black_box(write_mcap(&path, &capture, &samples)))
    });
    g.finish();
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::io::stderr().flush();
}

criterion_group!(benches, replay, mcap);
criterion_main!(benches);
