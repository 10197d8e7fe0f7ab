//! The control thread of `precut run` allocates nothing per cycle: the whole cycle — the
//! newest RTDE state of both arms, the adoption of a prepared camera frame from the hand-off,
//! `Controller::step`, speedj to both arms, publishing the joints to the camera thread, the
//! statistics — over 1000 steady-state cycles of a real `precut run --sim mockup-vine`
//! against the two in-process emulators (loopback only), with frames arriving meanwhile.
//!
//! A counting global allocator (this test binary's own), per thread and armed only on the
//! control thread (through the loop's cycle hook) from cycle [`ARM_AT`] to [`DISARM_AT`]:
//! the camera thread (rendering and perception allocate freely there), the emulators and the
//! setup are not counted. The counter is shown to count on the same thread, in the hook.
//!
//! The same run with `--record` (`RunParams::record`): queueing every adoption and step for
//! the writer thread adds no allocation either, and the trace it wrote verifies. The two runs
//! are one test, one after the other, because the hook's counters are process-wide.

use std::hint::black_box;
use std::sync::atomic::{AtomicU64, Ordering};

use precut_host::rt::r#loop::{ArmEndpoint, CycleMark, RunParams};
use precut_host::rt::recorder::RecordSpec;
use precut_host::rt::simworld::{self, CAMERA_HOST, GRASP_HOST};
use precut_host::rt::source::load_config;
use precut_host::sim::scene::Scene;

mod common;
use common::alloc::{self as counter, events, Counting};

#[global_allocator]
static A: Counting = Counting;

/// First counted cycle (0.6 s into the loop: buffers at their working size, frames flowing).
const ARM_AT: u64 = 300;
/// First cycle not counted.
const DISARM_AT: u64 = 1300;

static CANARY: AtomicU64 = AtomicU64::new(0);
static COUNTED: AtomicU64 = AtomicU64::new(u64::MAX);
static FRAMES_AT_ARM: AtomicU64 = AtomicU64::new(0);
static FRAMES_AT_DISARM: AtomicU64 = AtomicU64::new(0);

/// Runs on the control thread at the start of every cycle.
fn hook(m: &CycleMark) {
    if m.cycle == ARM_AT - 1 {
        // The counter counts on this thread.
        counter::arm(true);
        let before = events();
        let b = black_box(Box::new(m.cycle));
        drop(b);
        CANARY.store(events() - before, Ordering::SeqCst);
        counter::arm(false);
    } else if m.cycle == ARM_AT {
        FRAMES_AT_ARM.store(m.frames_adopted, Ordering::SeqCst);
        counter::reset();
        counter::arm(true);
    } else if m.cycle == DISARM_AT {
        counter::arm(false);
        COUNTED.store(events(), Ordering::SeqCst);
        FRAMES_AT_DISARM.store(m.frames_adopted, Ordering::SeqCst);
    }
}

fn reset() {
    CANARY.store(0, Ordering::SeqCst);
    COUNTED.store(u64::MAX, Ordering::SeqCst);
    FRAMES_AT_ARM.store(0, Ordering::SeqCst);
    FRAMES_AT_DISARM.store(0, Ordering::SeqCst);
}

#[test]
fn the_control_threads_cycle_allocates_nothing() {
    reset();
    counted_run(None);
    let dir = std::env::temp_dir().join(format!("precut-run-alloc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("run.trace");
    reset();
    let s = counted_run(Some(RecordSpec {
        path: path.clone(),
        level: 1,
        required: false,
        scene: "mockup-vine".into(),
        seed: 0,
    }));
    let rec = s.record.expect("the record report");
    assert!(!s.record_truncated, "{:?}", rec.truncated);
    assert_eq!(rec.cycles, s.cycles);
    let v = precut_host::golden::verify_file(&path).unwrap();
    assert!(v.ok, "{:?}", v.mismatch);
    assert_eq!((v.frames, v.cycles), (rec.frames, rec.cycles));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// One run of 4 s with the counter armed over the window; its summary.
fn counted_run(record: Option<RecordSpec>) -> precut_host::rt::r#loop::RunSummary {
    let recording = record.is_some();
    let scene = Scene::load("mockup-vine").unwrap();
    let mut p = RunParams::new(
        ArmEndpoint::new(CAMERA_HOST),
        ArmEndpoint::new(GRASP_HOST),
        load_config(None).unwrap(),
    );
    p.duration = Some(4.0);
    p.cycle_hook = Some(hook);
    // Not a deadline test (a shared machine, no RT kernel): do not let a slow stretch end
    // the run before the window closes.
    p.miss_streak_limit = 1_000;
    p.stall_cycles = 250;
    // Nor let the arms' RTDE watchdog stop a program over such a pause (20 Hz: 50 ms); the
    // loaded-VM limits of tools/record-acceptance.sh.
    p.watchdog_hz = 5.0;
    p.record = record;
    let out = simworld::run(&scene, p).unwrap();
    let s = &out.summary.run;
    assert_eq!(s.fault, None, "{:?}", s.fault_detail);
    assert!(s.cycles > DISARM_AT, "only {} cycles", s.cycles);
    // One allocation and its free.
    assert_eq!(
        CANARY.load(Ordering::SeqCst),
        2,
        "the counter does not count"
    );
    let frames = FRAMES_AT_DISARM.load(Ordering::SeqCst) - FRAMES_AT_ARM.load(Ordering::SeqCst);
    assert!(
        frames >= 10,
        "only {frames} frames adopted in the counted window"
    );
    // The commands moved the camera arm during the window (a real cycle, not an idle one).
    assert!(s.task.commanded_dq_c.iter().any(|v| v.abs() > 0.05));
    assert_eq!(
        COUNTED.load(Ordering::SeqCst),
        0,
        "allocations on the control thread in {} steady-state cycles (recording: {recording})",
        DISARM_AT - ARM_AT
    );
    s.clone()
}
