//! The emulators' side of a faulted run: what the arms did, sampled between their 2 ms cycles
//! ([`EmulatorHandle::with`]), independent of what `precut run` believes.
//!
//! - **Rest**: the time of the last sample at which either arm moved; minus the fault's start,
//!   the time from the fault to both arms at rest.
//! - **Stop reached**: the time of the last sample at which either arm was still driven (a
//!   speedj target not zero): from then on both arms decelerate (the loop's speedj to zero or
//!   speedStop, or a program stop by the RTDE watchdog), and the arm's deceleration then and
//!   the largest joint speed: the time the stop itself needs.
//! - **Clearance**: the smallest capsule distance of the arms' true joints (the core's
//!   [`precut_core::clearance::measure`]), against `clearance.clearance_stop`.
//! - **Commands** are checked where they pass the proxy ([`super::rtde::CommandStats`]).
//! - **After the loop** the monitor keeps watching: a link that holds packages (delay, stall)
//!   delivers the loop's last commands — its stop among them — after the loop has ended, and an
//!   arm stopped by its RTDE watchdog decelerates on its own. The watch ends when no proxy
//!   holds anything and both arms have been at rest for [`SETTLE_S`], or after
//!   [`DRAIN_TIMEOUT_S`] (then `settled` is false: an arm was still moving, or the link still
//!   held packages).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use precut_core::clearance::{self, ArmFrames, ClearanceMonitor};
use precut_core::config::Config;
use precut_core::kinematics::ArmKinematics;
use serde::Serialize;

use super::proxy::Clock;
use crate::ur::emulator::robot::Motion;
use crate::ur::emulator::EmulatorHandle;

#[derive(Clone, Copy, Debug)]
struct Sample {
    t: f64,
    qd: [f64; 6],
    q: [f64; 6],
    /// The deceleration of the arm's current motion towards rest [rad/s²], None while it is
    /// driven (a speedj with a target speed not zero).
    stopping: Option<f64>,
    /// The emulator's own controller time [s] (it stands still while the emulator is paused).
    emu_t: f64,
}

fn sample(h: &EmulatorHandle, clock: Clock) -> Sample {
    h.with(move |e| Sample {
        t: clock.secs(),
        qd: e.robot.qd,
        q: e.robot.q,
        stopping: match e.robot.motion {
            Motion::Idle => Some(f64::INFINITY),
            Motion::Stop { a } => Some(a),
            Motion::Speed { qd, a } if qd.iter().all(|v| *v == 0.0) => Some(a),
            Motion::Speed { .. } => None,
        },
        emu_t: e.robot.time(),
    })
}

/// Both arms at rest (and the links drained) for this long ends the watch after the loop [s]:
/// 50 emulator cycles, longer than any gap between the delivery of two held packages.
pub const SETTLE_S: f64 = 0.1;
/// The longest the watch goes on after the loop has ended [s]: above the largest link delay of
/// the fault table (0.2 s) plus a stop from qd_max at the emulator's program-stop deceleration
/// (0.25 s), with room for a loaded machine.
pub const DRAIN_TIMEOUT_S: f64 = 3.0;

/// After the true clearance was last inside `clearance_influence`, commands are judged as
/// shaped by the core's clearance damper for this long [s]: the loop acts on readings a few
/// cycles old.
pub const DAMPER_MARGIN_S: f64 = 0.02;

/// What the monitor saw.
#[derive(Clone, Debug, Default, Serialize)]
pub struct MonitorReport {
    pub samples: u64,
    /// Time of the last sample at which either arm moved [s from the run's start].
    pub last_motion_s: Option<f64>,
    /// Time of the last sample at which either arm was driven [s from the run's start]: the
    /// stop had reached both arms by the next sample.
    pub last_driven_s: Option<f64>,
    /// At the first sample after `last_driven_s`: the largest joint speed of either arm
    /// [rad/s], and the smallest deceleration of their stops [rad/s²] (the time the stop needs
    /// is about their ratio).
    pub stop_qd_max: f64,
    pub stop_decel: f64,
    /// From the first sample after `last_driven_s` to `last_motion_s` in the emulators' own
    /// controller time [s] (the larger of the two arms'): the stop's duration for the arm,
    /// without the time a paused machine added.
    pub stop_to_rest_emulator_s: f64,
    /// Smallest clearance of the true joints [m], and samples below clearance_stop.
    pub min_clearance_m: f64,
    pub clearance_violations: u64,
    /// When the loop ended [s from the run's start], and whether afterwards the links drained
    /// and both arms came to rest (for [`SETTLE_S`]) within [`DRAIN_TIMEOUT_S`].
    pub loop_end_s: Option<f64>,
    pub settled: bool,
    /// Whether either arm moved after the loop had ended (the link delivered held commands, or
    /// an arm was still decelerating).
    pub moved_after_loop: bool,
}

/// Samples `camera` and `grasp` until `loop_done` is set (when the loop has ended) and then
/// until the links are drained (every counter in `pending` is 0) and both arms have been at
/// rest for [`SETTLE_S`], at most [`DRAIN_TIMEOUT_S`] longer (module doc). Run it on a scoped
/// thread, before the emulators and proxies shut down.
pub fn watch(
    camera: &EmulatorHandle,
    grasp: &EmulatorHandle,
    cfg: &Config,
    clock: Clock,
    loop_done: &AtomicBool,
    pending: &[&AtomicU64],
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
    let mut rest_since: Option<f64> = None;
    // Whether the stop's first sample (after the last driven one) is in `r`.
    let mut stop_seen = false;
    let (mut emu_at_stop, mut emu_at_rest) = ([0.0f64; 2], [0.0f64; 2]);
    loop {
        if r.loop_end_s.is_none() && loop_done.load(Ordering::Relaxed) {
            r.loop_end_s = Some(clock.secs());
        }
        let s = [sample(camera, clock), sample(grasp, clock)];
        r.samples += 1;
        let moving = s.iter().any(|now| now.qd.iter().any(|v| v.abs() > 1e-9));
        if s.iter().any(|now| now.stopping.is_none()) {
            r.last_driven_s = Some(s[1].t);
            stop_seen = false;
        } else if !stop_seen {
            stop_seen = true;
            emu_at_stop = [s[0].emu_t, s[1].emu_t];
            r.stop_qd_max = s
                .iter()
                .flat_map(|now| now.qd)
                .fold(0.0, |m, v| m.max(v.abs()));
            r.stop_decel = s
                .iter()
                .filter_map(|now| now.stopping)
                .fold(f64::INFINITY, f64::min);
        }
        if moving {
            r.last_motion_s = Some(s[1].t);
            emu_at_rest = [s[0].emu_t, s[1].emu_t];
            r.moved_after_loop |= r.loop_end_s.is_some();
        }
        let drained = pending.iter().all(|p| p.load(Ordering::Relaxed) == 0);
        if moving || !drained {
            rest_since = None;
        } else if rest_since.is_none() {
            rest_since = Some(s[1].t);
        }
        let fc = ArmFrames::of(&kin_c, &s[0].q);
        let fg = ArmFrames::of(&kin_g, &s[1].q);
        let d = clearance::measure(clr.config(), &fc, &fg).min().distance;
        r.min_clearance_m = r.min_clearance_m.min(d);
        if d < cfg.clearance.clearance_influence {
            clock.note_damper(s[1].t + DAMPER_MARGIN_S);
        }
        if d < cfg.clearance.clearance_stop {
            r.clearance_violations += 1;
        }
        if let Some(end) = r.loop_end_s {
            let now = s[1].t;
            if rest_since.is_some_and(|t0| now - t0 >= SETTLE_S) {
                r.settled = true;
                break;
            }
            if now - end > DRAIN_TIMEOUT_S {
                break;
            }
        }
    }
    r.stop_to_rest_emulator_s = (0..2)
        .map(|i| (emu_at_rest[i] - emu_at_stop[i]).max(0.0))
        .fold(0.0, f64::max);
    r
}
