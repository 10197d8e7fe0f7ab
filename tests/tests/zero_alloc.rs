//! Zero allocation per cycle: a counting global allocator (this test binary's own) shows that
//! `Controller::ingest_frame` and `Controller::step` allocate nothing over a whole closed loop,
//! and that the counter does count.
//!
//! The counter is per thread (a const thread-local, no lazy initialisation, so the allocator
//! can read it) and armed only around the core calls: the test harness's own threads and the
//! loop's bookkeeping outside the window are not counted.

use std::hint::black_box;

use precut_core::cloud::Frame;
use precut_core::controller::{Controller, IngestReport, Measurements};
use precut_core::coordinate::Phase;
use precut_host::bench::stack::on_thread;
use precut_host::bench::synth::{Case, KinematicArms, Scene, FPS};

mod common;
use common::alloc::{self as counter, counted, Counting};

#[global_allocator]
static ALLOCATOR: Counting = Counting;

#[test]
fn the_counter_counts() {
    let (v, n) = counted(|| black_box(Vec::<u64>::with_capacity(16)));
    assert_eq!(n, 1, "one allocation");
    let (_, n) = counted(|| drop(v));
    assert_eq!(n, 1, "one deallocation");
    let (_, n) = counted(|| {
        let mut s = String::new();
        for i in 0..100 {
            s.push_str(black_box(&i.to_string()));
        }
        black_box(s)
    });
    assert!(n >= 100, "{n}");
    let (_, n) = counted(|| black_box(3u64).pow(2));
    assert_eq!(n, 0);
}

/// Counts of one closed loop.
#[derive(Debug, Default)]
struct Run {
    allocations: u64,
    steps: u64,
    accepted: u64,
    phases: [u64; 4],
    /// The first fault latched, if any (named in a failure's message).
    fault: Option<&'static str>,
}

/// A closed loop of `seconds`: both arms integrate the commands (kinematic speedj), a `case`
/// frame at 30 Hz (until `frames_until` [s]) with the header at the current poses; only the
/// core calls are counted.
fn closed_loop(case: Case, seconds: f64, frames_until: f64, force: [f64; 3]) -> Run {
    let scene = Scene::lab();
    let dt = scene.cfg.joint_space.dt;
    let mut ctl = Box::new(Controller::new(&scene.cfg, scene.p_r0()).expect("paper config"));
    let mut frame = Box::new(Frame::new());
    let mut arms = KinematicArms::at(&scene);
    let mut run = Run::default();
    let mut next_frame = 0u64;
    let cycles = (seconds / dt) as u64;
    for k in 0..cycles {
        let t = k as f64 * dt;
        if t <= frames_until && (t * FPS) as u64 >= next_frame {
            next_frame += 1;
            let p_c = scene.kin_c.fk(&arms.q_c).translation.vector;
            let p_g = scene.kin_g.fk(&arms.q_g).translation.vector;
            scene.fill(case, &mut frame, t, p_c, p_g);
            let (r, n) = counted(|| ctl.ingest_frame(&frame, t));
            run.allocations += n;
            if matches!(r, IngestReport::Accepted(_)) {
                run.accepted += 1;
            }
        }
        let m = Measurements {
            q_c: arms.q_c,
            qd_c: arms.qd_c,
            q_g: arms.q_g,
            qd_g: arms.qd_g,
            f: force,
        };
        let (cmd, n) = counted(|| ctl.step(&m, t));
        run.allocations += n;
        run.steps += 1;
        if run.fault.is_none() {
            run.fault = cmd.telemetry.fault.map(|f| f.as_str());
        }
        run.phases[match cmd.telemetry.phase {
            Some(Phase::Reach) => 0,
            Some(Phase::Bimanual) => 1,
            Some(Phase::PreCut) => 2,
            _ => 3,
        }] += 1;
        // The arms follow the command within qdd_max, as a UR's speedj does: the controller's
        // command may step faster where the clearance damper acts (docs/reliability.md), and
        // an arm that jumped with it would read as an implausible measurement.
        let qdd = scene.cfg.joint_space.qdd_max;
        let follow = |cmd: &[f64; 6], now: &[f64; 6]| {
            core::array::from_fn::<f64, 6, _>(|i| {
                let a = qdd[i] * dt;
                cmd[i].clamp(now[i] - a, now[i] + a)
            })
        };
        let (qd_c, qd_g) = (follow(&cmd.qd_c, &arms.qd_c), follow(&cmd.qd_g, &arms.qd_g));
        arms.apply(&qd_c, &qd_g, dt);
    }
    run
}

#[test]
fn ingest_and_step_allocate_nothing_over_closed_loops() {
    let runs = on_thread(64 << 20, || {
        [
            (Case::Mockup, closed_loop(Case::Mockup, 3.0, 9.9, [0.0; 3])),
            // A pull along the stem: the force law and its integral run.
            (
                Case::Mockup,
                closed_loop(Case::Mockup, 1.0, 9.9, [0.0, 0.0, -2.0]),
            ),
            // Frames stop after 0.1 s: frame timeout, fault, stop ramp, ignored frames.
            (Case::Empty, closed_loop(Case::Empty, 1.0, 0.1, [0.0; 3])),
            (Case::Full, closed_loop(Case::Full, 0.3, 9.9, [0.0; 3])),
        ]
    })
    .unwrap();
    for (case, run) in &runs {
        assert_eq!(run.allocations, 0, "{}: {run:?}", case.as_str());
        assert!(run.steps > 0);
    }
    // The loops did real work: frames were perceived and the bimanual branch ran.
    let mockup = &runs[0].1;
    assert!(mockup.accepted >= 85, "{mockup:?}");
    assert!(mockup.phases[1] > 0, "no bimanual cycle: {mockup:?}");
    // Without frames the controller faults (frame timeout) and stops: that path too.
    assert!(runs[2].1.phases[3] > 0, "{:?}", runs[2].1);
}

/// Arms the counter around each core call of a recorded simulator run.
#[derive(Default)]
struct ArmedCalls {
    calls: u64,
    allocations: u64,
}

impl precut_host::golden::Probe for ArmedCalls {
    fn enter(&mut self) {
        self.calls += 1;
        counter::reset();
        counter::arm(true);
    }
    fn exit(&mut self) {
        counter::arm(false);
        self.allocations += counter::events();
    }
}

/// Issue 6, items 1 and 2 in one simulator run: the whole default `mockup-vine` run (to the
/// pre-cut state) with the counter armed only inside `Controller::ingest_frame` and
/// `Controller::step`; 0 allocations, one armed window per frame and per cycle. The same run
/// is recorded as a golden trace and `verify` replays it bit for bit.
#[test]
fn whole_mockup_run_allocates_nothing_and_its_trace_verifies() {
    use precut_host::cli::sim::config_for;
    use precut_host::golden::{self, Compression, RecordOptions};
    use precut_host::sim::scene::Scene;

    let scene = Scene::load("mockup-vine").unwrap();
    let cfg = config_for(&scene, None).unwrap();
    let out =
        std::env::temp_dir().join(format!("precut-whole-mockup-{}.trace", std::process::id()));
    let mut probe = ArmedCalls::default();
    let opts = RecordOptions {
        compression: Compression::Zlib(1),
        ..Default::default()
    };
    let rec = golden::record(&scene, &cfg, &out, opts, &mut probe).unwrap();
    let s = &rec.summary;
    println!(
        "{} frames, {} cycles, {} bytes, {} armed calls, {} allocations",
        rec.frames, rec.cycles, rec.bytes, probe.calls, probe.allocations
    );
    assert!(s.reached_precut, "{}", s.reason);
    assert!(s.bimanual_start_s.is_some());
    assert_eq!(probe.allocations, 0, "{} armed calls", probe.calls);
    assert_eq!(probe.calls, rec.frames + rec.cycles);
    // The run's own counts: cycles 0..=n stepped; every captured frame but those still in
    // flight (the capture latency, at most 2 frames) was handed over.
    assert_eq!(rec.cycles, s.cycles + 1);
    assert!(
        rec.frames <= u64::from(s.frames) && rec.frames + 2 >= u64::from(s.frames),
        "{} frames ingested, {} captured",
        rec.frames,
        s.frames
    );
    assert!(
        rec.frames > 800 && rec.cycles > 14_000,
        "{} frames, {} cycles",
        rec.frames,
        rec.cycles
    );
    let v = golden::verify_file(&out);
    std::fs::remove_file(&out).unwrap();
    let v = v.unwrap();
    assert!(v.ok, "{:?}", v.mismatch);
    assert_eq!((v.frames, v.cycles), (rec.frames, rec.cycles));
}

/// The counter sees an allocation made inside an armed window of the probe.
#[test]
fn the_probe_counts_allocations_inside_its_window() {
    use precut_host::golden::Probe;
    let mut p = ArmedCalls::default();
    p.enter();
    black_box(Vec::<u8>::with_capacity(8));
    p.exit();
    black_box(Vec::<u8>::with_capacity(8));
    assert_eq!((p.calls, p.allocations), (1, 2), "alloc + dealloc");
}
