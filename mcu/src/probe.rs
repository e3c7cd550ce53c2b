//! Footprint probes: each `size_*` binary links exactly one component (plus the runtime) so
//! `scripts/mcu_size.py` can report its flash (.text + .rodata) and static RAM
//! (.data + .bss) as the difference to `size_base`. State lives in a `static` (via
//! `cortex_m::singleton!`), as firmware would keep it, so it shows up in `.bss`. Inputs pass
//! through `black_box` so nothing is folded away.

use core::hint::black_box;

use imu_core::calib::magnetic::{MagCalibrator, MagCriteria, MagModel};
use imu_core::orientation::{OriFilter, OriParams};
use imu_core::pipeline::{ModulePipeline, PipelineConfig};
use imu_core::tracker::{Tracker, TrackerConfig};
use imu_core::{ImuSample, SampleFlags};

use crate::harness::exit;

/// Iterations each probe runs before exiting (it is built to be measured, but it runs too).
const ITERATIONS: u64 = 100;

fn input(k: u64) -> ImuSample {
    black_box(ImuSample {
        t_us: 1000 * (k + 1),
        acc_m_s2: [0.1, -0.2, 9.8],
        gyr_rad_s: [0.01, 0.02, -0.03],
        mag: [f32::NAN; 3],
        flags: SampleFlags(0),
    })
}

/// Runtime only: the baseline the other probes are measured against.
pub fn base() -> ! {
    let mut acc = 0u64;
    for k in 0..ITERATIONS {
        acc = acc.wrapping_add(black_box(input(k)).t_us);
    }
    black_box(acc);
    exit(true)
}

/// The per-module pipeline (SI entry, default configuration).
pub fn pipeline() -> ! {
    let Some(p) =
        cortex_m::singleton!(: ModulePipeline = ModulePipeline::new(PipelineConfig::default()))
    else {
        exit(false)
    };
    let mut ok = true;
    for k in 0..ITERATIONS {
        ok &= black_box(p.process_sample(&input(k))).is_ok();
    }
    exit(ok)
}

/// Magnetometer calibration: the streaming sums and one fit.
pub fn mag_calibration() -> ! {
    let Some(c) = cortex_m::singleton!(: MagCalibrator = MagCalibrator::new()) else {
        exit(false)
    };
    for k in 0..ITERATIONS {
        let a = k as f32 * 0.1;
        c.push(black_box([
            libm::cosf(a) * 20.0,
            libm::sinf(a) * 20.0,
            -40.0,
        ]));
    }
    let fit = c.fit(MagModel::Auto, &black_box(MagCriteria::default()));
    black_box(&fit);
    exit(true)
}

/// The 6D orientation filter.
pub fn orientation6d() -> ! {
    let Some(f) = cortex_m::singleton!(: OriFilter = OriFilter::new(OriParams::six_d())) else {
        exit(false)
    };
    for k in 0..ITERATIONS {
        black_box(f.update(&input(k)));
    }
    exit(true)
}

/// The tracker on a `links`-link hinge chain (see [`crate::workloads::build_chain`]).
pub fn chain(links: usize) -> ! {
    let Ok(spec) = crate::workloads::build_chain(black_box(links)) else {
        exit(false)
    };
    let Some(slot) = cortex_m::singleton!(: Option<Tracker> = None) else {
        exit(false)
    };
    let Ok(tracker) = Tracker::new(&spec, &TrackerConfig::default()) else {
        exit(false)
    };
    let t = slot.insert(tracker);
    let mut ok = true;
    for k in 0..ITERATIONS {
        for i in 0..links {
            ok &= t.update(i, &input(k)).is_ok();
        }
    }
    black_box(t);
    exit(ok)
}

/// Everything a 6-link firmware runs: per sensor a pipeline and a 6D filter, then the tracker.
pub fn firmware() -> ! {
    const LINKS: usize = crate::workloads::FIRMWARE_LINKS;
    let Ok(spec) = crate::workloads::build_chain(black_box(LINKS)) else {
        exit(false)
    };
    let Some(pipes) = cortex_m::singleton!(: [ModulePipeline; LINKS] =
        [ModulePipeline::new(PipelineConfig::default()); LINKS])
    else {
        exit(false)
    };
    let Some(filters) =
        cortex_m::singleton!(: [OriFilter; LINKS] = [OriFilter::new(OriParams::six_d()); LINKS])
    else {
        exit(false)
    };
    let Some(slot) = cortex_m::singleton!(: Option<Tracker> = None) else {
        exit(false)
    };
    let Ok(tracker) = Tracker::new(&spec, &TrackerConfig::default()) else {
        exit(false)
    };
    let t = slot.insert(tracker);
    let mut ok = true;
    for k in 0..ITERATIONS {
        for i in 0..LINKS {
            match pipes[i].process_sample(&input(k)) {
                Ok(clean) => {
                    black_box(filters[i].update(&clean));
                    ok &= t.update(i, &clean).is_ok();
                }
                Err(_) => ok = false,
            }
        }
    }
    black_box(t);
    exit(ok)
}

/// Defines the `#[entry]` and a minimal panic handler (exit with failure, no formatting) of a
/// footprint probe binary running `$body`.
#[macro_export]
macro_rules! probe_main {
    ($body:expr) => {
        #[cortex_m_rt::entry]
        fn main() -> ! {
            $body
        }

        #[panic_handler]
        fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
            $crate::harness::exit(false)
        }
    };
}
