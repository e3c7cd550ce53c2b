//! Synthetic display data for benchmarks and tests of the UI alone.
//!
//! Not a source: it never goes through the pipeline. It fills a [`Store`] the way a long stream
//! would (every ring full), so the drawing cost of the worst case can be measured without
//! hardware or the simulator.

use crate::app::GuiApp;
use crate::backend::{
    Batch, FeedError, FeedInfo, JointFrame, JointInfo, JointKind, LinkHealth, ModuleFrame,
    ModuleHealth, PoseFrame, SegmentLine,
};
use crate::store::Store;

/// A stream of 32 modules (`m0`…`m31`) at 1 kHz on a 31-joint chain, every fourth joint
/// spherical: the largest network the protocol addresses.
pub fn info_32_modules() -> FeedInfo {
    FeedInfo {
        label: "synthetic: 32 modules at 1 kHz".into(),
        modules: (0..32).collect(),
        module_names: (0..32).map(|i| format!("m{i}")).collect(),
        joints: (0..31)
            .map(|j| JointInfo {
                name: format!("j{j}"),
                kind: if j % 4 == 0 {
                    JointKind::Spherical
                } else {
                    JointKind::Hinge
                },
            })
            .collect(),
        duration_s: None,
        seekable: false,
        paced: true,
    }
}

/// An app that shows `info` as if connected, with a worker that opens nothing: the UI alone,
/// fed by [`batch_at`] / [`fill_store`].
pub fn app_showing(info: FeedInfo) -> GuiApp {
    let mut app = GuiApp::with_opener(Box::new(|_, _| {
        Err(FeedError::fatal("synthetic display data: no source"))
    }));
    app.store.reset(info.clone());
    app.connected = Some(info);
    app
}

/// One batch of `modules` modules' display samples at time `t_s`, with joint angles for every
/// joint the store knows and a pose of a planar zig-zag chain.
pub fn batch_at(store: &Store, modules: u8, t_s: f64, rate_hz: f64) -> Batch {
    let mut b = Batch::default();
    for m in 0..modules {
        let ph = f64::from(m) * 0.3;
        let s = ((t_s * 2.0 + ph).sin()) as f32;
        let c = ((t_s * 2.0 + ph).cos()) as f32;
        b.modules.push(ModuleFrame {
            module: m,
            t_s,
            raw_acc_m_s2: [0.3 * s + 0.02, 0.3 * c, 9.81 + 0.05 * s],
            raw_gyr_rad_s: [0.8 * c + 0.01, 0.4 * s, 0.1 * c],
            acc_m_s2: [0.3 * s, 0.3 * c, 9.81],
            gyr_rad_s: [0.8 * c, 0.4 * s, 0.1 * c],
            gyr_bias_rad_s: [0.01, -0.004, 0.002],
            at_rest: s.abs() < 0.1,
            flags: 0,
        });
    }
    let joints = store.joints.len();
    for j in 0..joints {
        let a = ((t_s + j as f64 * 0.2).sin() * 0.8) as f32;
        b.joints.push(JointFrame {
            joint: j,
            t_s,
            angles_rad: [a, 0.5 * a, -0.3 * a],
        });
    }
    let mut p = [0.0f32; 3];
    let mut segments = Vec::new();
    for k in 0..=joints.min(31) {
        let ang = 0.3 * (t_s as f32 + k as f32).sin();
        let (sa, ca) = (ang * 0.5).sin_cos();
        let end = [
            p[0] + 0.05 * (k as f32 * 0.4).cos(),
            p[1] + 0.05 * (k as f32 * 0.4).sin(),
            p[2] + 0.02,
        ];
        segments.push(SegmentLine {
            name: format!("s{k}"),
            origin_m: p,
            end_m: end,
            quat: [ca, sa, 0.0, 0.0],
        });
        p = end;
    }
    b.pose = Some(PoseFrame { t_s, segments });
    b.health = Some(LinkHealth {
        modules: (0..modules)
            .map(|m| ModuleHealth {
                name: format!("m{m}"),
                module: m,
                frames_per_s: rate_hz,
                frames: (t_s * rate_hz) as u64,
                drops: u64::from(m % 3),
            })
            .collect(),
        crc_errors: 0,
        decode_errors: 0,
        bytes: 0,
    });
    b
}

/// Fills every module ring of `store` (and the joint rings) to capacity with `modules`
/// modules' display samples at `display_rate_hz`; `source_rate_hz` is the rate shown in the
/// health table.
pub fn fill_store(store: &mut Store, modules: u8, display_rate_hz: f64, source_rate_hz: f64) {
    let n = store.module_capacity();
    for k in 0..n {
        let t_s = k as f64 / display_rate_hz;
        let b = batch_at(store, modules, t_s, source_rate_hz);
        store.ingest(b);
    }
}
