//! No panic on any input: a seeded random harness (run in `cargo test`, a few seconds) drives
//! `Controller::ingest_frame` and `Controller::step` with arbitrary frames and measurements —
//! NaN, ±∞, huge and subnormal values, time going backwards or not finite, empty, degenerate
//! and full frames — and checks that nothing panics and that every command is finite and within
//! the joint speed limits `qd_max`.
//!
//! On a failure the message names the seed of the sequence: `PRECUT_NO_PANIC_SEED=<seed>`
//! replays that one sequence; `PRECUT_NO_PANIC_CASES=<n>` runs more sequences.

use std::panic::{catch_unwind, AssertUnwindSafe};

use precut_core::cloud::{Frame, FRAME_CAP, STEM_CAP};
use precut_core::controller::{Command, Controller, IngestReport, Measurements};
use precut_core::coordinate::Phase;
use precut_core::Vec3;
use precut_host::bench::stack::on_thread;
use precut_host::bench::synth::{Case, Rng, Scene};

/// A value from a palette that mixes the ordinary with every IEEE-754 corner.
fn wild(rng: &mut Rng, typical: f64) -> f64 {
    match rng.below(16) {
        0 => f64::NAN,
        1 => f64::INFINITY,
        2 => f64::NEG_INFINITY,
        3 => f64::MAX,
        4 => -f64::MAX,
        5 => f64::MIN_POSITIVE * 0.5, // subnormal
        6 => -0.0,
        7 => 1e150 * rng.range(-1.0, 1.0),
        8 => f64::from_bits(rng.next_u64()),
        _ => typical * rng.range(-1.0, 1.0),
    }
}

/// Mostly plausible measurements near the scene's joints, sometimes wild in one or all fields.
fn measurements(rng: &mut Rng, scene: &Scene, calm: bool) -> Measurements {
    let mut m = Measurements {
        q_c: scene.q_c,
        qd_c: [0.0; 6],
        q_g: scene.q_g,
        qd_g: [0.0; 6],
        f: [0.0; 3],
    };
    // Jitter a plausible reading can have: two readings differ by less than the plausibility
    // screen's joint-step floor (plausibility.joint_step_floor = 1 mrad), so the calm cycles
    // reach the laws instead of the implausible-measurement fault.
    for i in 0..6 {
        m.q_c[i] += rng.range(-4e-4, 4e-4);
        m.q_g[i] += rng.range(-4e-4, 4e-4);
        m.qd_c[i] = rng.range(-1e-3, 1e-3);
        m.qd_g[i] = rng.range(-1e-3, 1e-3);
    }
    for f in &mut m.f {
        *f = rng.range(-5.0, 5.0);
    }
    // Rare enough that most sequences run a while before a fault latches (after which
    // frames are ignored and every command is the stop ramp).
    match if calm { 99 } else { rng.below(20) } {
        0 => {
            // One wild field.
            let which = rng.below(27) as usize;
            let v = wild(rng, 10.0);
            match which {
                0..=5 => m.q_c[which] = v,
                6..=11 => m.qd_c[which - 6] = v,
                12..=17 => m.q_g[which - 12] = v,
                18..=23 => m.qd_g[which - 18] = v,
                _ => m.f[which - 24] = v,
            }
        }
        1 => {
            // Everything wild, with large joint angles.
            for i in 0..6 {
                m.q_c[i] = wild(rng, 1e3);
                m.qd_c[i] = wild(rng, 1e3);
                m.q_g[i] = wild(rng, 1e3);
                m.qd_g[i] = wild(rng, 1e3);
            }
            for f in &mut m.f {
                *f = wild(rng, 100.0);
            }
        }
        2 => {
            // Near joint limits, moving towards them.
            for i in 0..6 {
                m.q_c[i] = scene.cfg.joint_space.q_max[i] - rng.range(0.0, 0.1);
                m.qd_c[i] = 1.0;
            }
        }
        _ => {}
    }
    m
}

/// A frame of one of many shapes: the benchmark scenes, random clouds of every scale,
/// degenerate ones (one point repeated, collinear, all stem), over capacity.
fn fill_frame(rng: &mut Rng, scene: &Scene, frame: &mut Frame, t: f64) {
    let p_c = if rng.below(8) == 0 {
        Vec3::new(wild(rng, 1.0), wild(rng, 1.0), wild(rng, 1.0))
    } else {
        scene.p_c + Vec3::new(rng.range(-0.05, 0.05), 0.0, rng.range(-0.05, 0.05))
    };
    let p_g = if rng.below(8) == 0 {
        Vec3::new(wild(rng, 1e6), 0.0, 0.0)
    } else {
        scene.p_g
    };
    let t_cap = if rng.below(10) == 0 {
        wild(rng, 10.0)
    } else {
        t
    };
    let kind = rng.below(24);
    if kind < 2 {
        // The benchmark's frames (mock-up, full; rarely: the cost of the others is large).
        let case = if kind == 0 { Case::Mockup } else { Case::Empty };
        let _ = frame.begin(t_cap, p_c, p_g, scene.cfg.perception.stem_range);
        if case == Case::Mockup {
            scene.mockup_points(frame, rng.next_u64());
        }
        return;
    }
    let range = if rng.below(3) == 0 {
        wild(rng, 1.0)
    } else {
        scene.cfg.perception.stem_range
    };
    // A refused header leaves the frame empty: ingesting it must be safe too.
    let _ = frame.begin(t_cap, p_c, p_g, range);
    let centre = scene.stem_top;
    let n = match rng.below(40) {
        0..=3 => 0,
        4..=7 => rng.below(8) as usize,
        8 => FRAME_CAP + 10, // over capacity: refused points
        9..=11 => STEM_CAP + 50,
        _ => rng.below(600) as usize,
    };
    let scale = match rng.below(5) {
        0 => 1e-12,
        1 => 1e6,
        2 => 1e150,
        _ => 0.05,
    };
    let shape = rng.below(5);
    let fixed = centre + rng.direction() * 0.01;
    let axis = rng.direction();
    for i in 0..n {
        let p = match shape {
            0 => fixed,                                         // one point repeated
            1 => centre + axis * (scale * i as f64 / n as f64), // collinear
            2 => Vec3::new(wild(rng, 1.0), wild(rng, 1.0), wild(rng, 1.0)),
            _ => centre + rng.direction() * (scale * rng.unit()),
        };
        let is_stem = match rng.below(4) {
            0 => true,
            1 => false,
            _ => i % 3 == 0,
        };
        let _ = frame.push(p, is_stem);
    }
}

/// The contract checked after every step.
fn check(cmd: &Command, qd_max: &[f64; 6]) -> Result<(), String> {
    for (arm, qd) in [("camera", &cmd.qd_c), ("grasp", &cmd.qd_g)] {
        for (i, &v) in qd.iter().enumerate() {
            if !v.is_finite() {
                return Err(format!("{arm} qd[{i}] = {v} is not finite"));
            }
            if v.abs() > qd_max[i] * (1.0 + 1e-12) {
                return Err(format!("{arm} qd[{i}] = {v} exceeds qd_max {}", qd_max[i]));
            }
        }
    }
    Ok(())
}

/// One random sequence of calls on a fresh controller.
fn sequence(seed: u64, scene: &Scene, frame: &mut Frame, seen: &mut Seen) -> Result<(), String> {
    let mut rng = Rng::new(seed);
    let mut ctl =
        Box::new(Controller::new(&scene.cfg, scene.p_r0()).map_err(|e| format!("{e:?}"))?);
    let dt = scene.cfg.joint_space.dt;
    let mut t = rng.range(-10.0, 10.0);
    let calls = 50 + rng.below(400);
    // The first `calm` cycles get plausible measurements and times (frames stay arbitrary):
    // the normal branches run; afterwards anything goes and a fault soon latches.
    let calm = rng.below(calls);
    // One sequence in four: after the calm cycles a joint reading runs away at 50 rad/s (a
    // broken encoder), which the plausibility screen rejects until the fault latches.
    let runaway = rng.below(4) == 0;
    for c in 0..calls {
        match if c < calm { 99 } else { rng.below(30) } {
            0 => t -= rng.range(0.0, 1.0), // backwards
            1 => t = wild(&mut rng, 1e6),
            2 => t += rng.range(0.0, 2.0), // a long gap
            _ => t += dt,
        }
        // About the camera rate (one frame per 16 cycles).
        if rng.below(16) == 0 {
            fill_frame(&mut rng, scene, frame, t);
            let t_in = if rng.below(20) == 0 {
                wild(&mut rng, 1.0)
            } else {
                t
            };
            if let IngestReport::Accepted(p) = ctl.ingest_frame(frame, t_in) {
                seen.accepted += 1;
                seen.perceived_ok += u64::from(p.status.as_str() == "ok");
            }
        }
        let mut m = measurements(&mut rng, scene, c < calm);
        if runaway && c >= calm {
            m.q_c[0] += 0.1 * (c - calm + 1) as f64;
        }
        let cmd = ctl.step(&m, t);
        check(&cmd, &scene.cfg.joint_space.qd_max).map_err(|e| format!("call {c}: {e}"))?;
        match cmd.telemetry.phase {
            Some(Phase::Bimanual) => seen.bimanual += 1,
            Some(Phase::Fault) => {
                seen.fault += 1;
                if let Some(f) = cmd.telemetry.fault {
                    *seen.faults.entry(f.as_str()).or_insert(0) += 1;
                }
            }
            _ => {}
        }
        seen.steps += 1;
    }
    Ok(())
}

/// What the harness exercised (so that it cannot silently test only the stop ramp).
#[derive(Debug, Default)]
struct Seen {
    steps: u64,
    accepted: u64,
    perceived_ok: u64,
    bimanual: u64,
    fault: u64,
    faults: std::collections::BTreeMap<&'static str, u64>,
}

#[test]
fn arbitrary_frames_and_measurements_never_panic_and_commands_stay_bounded() {
    let only: Option<u64> = std::env::var("PRECUT_NO_PANIC_SEED")
        .ok()
        .and_then(|s| s.parse().ok());
    let cases: u64 = std::env::var("PRECUT_NO_PANIC_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(120);
    let failures = on_thread(64 << 20, move || {
        let scene = Scene::lab();
        let mut frame = Box::new(Frame::new());
        let seeds: Vec<u64> = match only {
            Some(s) => vec![s],
            None => (0..cases).map(|i| 0x5eed_0000 + i).collect(),
        };
        let mut failures = Vec::new();
        let mut seen = Seen::default();
        for seed in seeds {
            let r = catch_unwind(AssertUnwindSafe(|| {
                sequence(seed, &scene, &mut frame, &mut seen)
            }));
            match r {
                Ok(Ok(())) => {}
                Ok(Err(e)) => failures.push(format!("seed {seed}: {e}")),
                Err(_) => failures.push(format!("seed {seed}: PANIC")),
            }
            if failures.len() >= 5 {
                break;
            }
        }
        (failures, seen)
    })
    .unwrap();
    let (failures, seen) = failures;
    eprintln!("no_panic: {seen:?}");
    assert!(
        failures.is_empty(),
        "replay with PRECUT_NO_PANIC_SEED=<seed>:\n{}",
        failures.join("\n")
    );
    if only.is_none() {
        // Every branch was reached many times.
        assert!(seen.steps > 20_000, "{seen:?}");
        assert!(seen.accepted > 250 && seen.perceived_ok > 40, "{seen:?}");
        assert!(seen.bimanual > 5_000 && seen.fault > 5_000, "{seen:?}");
        assert!(seen.faults.len() >= 4, "{seen:?}");
    }
}
