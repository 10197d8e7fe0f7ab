//! The emulators' side of a faulted run: what the arms did, sampled between their 2 ms cycles
//! ([`EmulatorHandle::with`]), independent of what `precut run` believes.
//!
//! - **Rest**: the time of the last sample at which either arm moved; minus the fault's start,
//!   the time from the fault to both arms at rest.
//! - **Clearance**: the smallest capsule distance of the arms' true joints (the core's
//!   [`precut_core::clearance::measure`]), against `clearance.clearance_stop`.
//! - **Commands** are checked where they pass the proxy ([`super::rtde::CommandStats`]).

use std::sync::atomic::{AtomicBool, Ordering};

use precut_core::clearance::{self, ArmFrames, ClearanceMonitor};
use precut_core::config::Config;
use precut_core::kinematics::ArmKinematics;
use serde::Serialize;

use super::proxy::Clock;
use crate::ur::emulator::EmulatorHandle;

#[derive(Clone, Copy, Debug)]
struct Sample {
    t: f64,
    qd: [f64; 6],
    q: [f64; 6],
}

fn sample(h: &EmulatorHandle, clock: Clock) -> Sample {
    h.with(move |e| Sample {
        t: clock.secs(),
        qd: e.robot.qd,
        q: e.robot.q,
    })
}

/// What the monitor saw.
#[derive(Clone, Debug, Default, Serialize)]
pub struct MonitorReport {
    pub samples: u64,
    /// Time of the last sample at which either arm moved [s from the run's start].
    pub last_motion_s: Option<f64>,
    /// Smallest clearance of the true joints [m], and samples below clearance_stop.
    pub min_clearance_m: f64,
    pub clearance_violations: u64,
}

/// Samples `camera` and `grasp` until `stop` (set it before the emulators shut down; run this
/// on a scoped thread).
pub fn watch(
    camera: &EmulatorHandle,
    grasp: &EmulatorHandle,
    cfg: &Config,
    clock: Clock,
    stop: &AtomicBool,
) -> MonitorReport {
    let (kin_c, kin_g) = (
        ArmKinematics::new(&cfg.arms.camera),
        ArmKinematics::new(&cfg.arms.grasp),
    );
    let clr = ClearanceMonitor::new(cfg);
    let mut r = MonitorReport {
        min_clearance_m: f64::INFINITY,
        ..MonitorReport::default()
    };
    while !stop.load(Ordering::Relaxed) {
        let s = [sample(camera, clock), sample(grasp, clock)];
        r.samples += 1;
        for now in &s {
            if now.qd.iter().any(|v| v.abs() > 1e-9) {
                r.last_motion_s = Some(now.t);
            }
        }
        let fc = ArmFrames::of(&kin_c, &s[0].q);
        let fg = ArmFrames::of(&kin_g, &s[1].q);
        let d = clearance::measure(clr.config(), &fc, &fg).min().distance;
        r.min_clearance_m = r.min_clearance_m.min(d);
        if d < cfg.clearance.clearance_stop {
            r.clearance_violations += 1;
        }
    }
    r
}
