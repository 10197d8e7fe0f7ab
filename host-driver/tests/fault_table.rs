//! Faults in the field: every fault of the proxy ([`precut_host::faultnet`]) at one level on the
//! camera arm's link of `precut run --sim mockup-vine` (the real-time loop against two
//! emulators on 127.0.0.1/127.0.0.2), seeded, and bit flips in `actual_q` at 1 per 1,000
//! packages for 60 s of loop time. Each row must ride through with every command within
//! qd_max, qdd_max and the clearance (as the emulators saw them), or stop with its fault's own
//! named reason and both arms at rest within 100 ms of the fault becoming detectable (for a
//! delay: plus the link's delay, which the stop itself has to cross).
//!
//! The stop rules that no row tests are relaxed, so that a pause of the shared machine does not
//! end a row before its fault says anything: no stop on a streak of missed deadlines (they are
//! counted and shown), a stall bound of 50 cycles (100 ms) that only a silent link reaches. A
//! row that still stops for a reason that is not its fault's (a stall of the other arm's link)
//! fails; it is run once more, and the table says so.
//!
//! Real time on a shared 2-core machine: run one at a time by `tests/interop/run_faults.sh`
//! (a step of `.ci/run`), which also writes `docs/reliability.md`'s table from these runs
//! (`PRECUT_RELIABILITY_DOC=docs/reliability.md`). `PRECUT_FAULT_ROWS=a,b` runs only the rows
//! whose spec contains one of the words.

use std::fmt::Write as _;

use precut_host::faultnet::monitor::DRAIN_TIMEOUT_S;
use precut_host::faultnet::FaultPlan;
use precut_host::rt::r#loop::{ArmEndpoint, RunParams, Which};
use precut_host::rt::simworld::{self, FaultSetup, SimRunSummary, CAMERA_HOST, GRASP_HOST};
use precut_host::rt::source;
use precut_host::sim::scene::Scene;

const SCENE: &str = "mockup-vine";
/// The fault starts this long after the loop's first cycle [s], and the loop runs this long [s].
const START_S: f64 = 2.0;
const LOOP_S: f64 = 5.0;
/// The link's stall bound in the table (`--stall-cycles`): 50 cycles = 100 ms. The default
/// (10 = 20 ms) trips on a pause of the shared CI machine with no fault injected; 100 ms of
/// silence is a link fault on any machine that holds a 2 ms loop at all.
const STALL_CYCLES: u32 = 50;
/// A streak of missed deadlines is not a stop rule under test here (`--max-missed-streak`):
/// the misses are counted and shown in the table.
const MISS_STREAK: u32 = 1_000_000;
/// The stop bound of the acceptance: the stop reaches both arms within this of the fault
/// becoming detectable [s] (plus a delaying link's delay); then they are at rest within the
/// deceleration that their speed needs (see docs/reliability.md: from full speed that alone is
/// more than 100 ms).
const STOP_BOUND_S: f64 = 0.100;
/// Between the stop reaching the arms and rest, beyond the deceleration itself, in the
/// emulators' time [ms]: the monitor's sampling (one emulator cycle each) and the cycle in
/// which the stop arrives.
const STOP_SLACK_MS: f64 = 10.0;

/// What a row must do.
#[derive(Clone, Copy)]
enum Expect {
    /// Ride through (the fault is too small to be a fault, or the screens reject what it
    /// corrupts), or stop with one of these reasons (a corrupted reading the screens turned
    /// into a named fault is a safe stop, never a pass of a wrong reason).
    Ride(&'static [&'static str]),
    /// Stop with one of these reasons; the fault becomes detectable `detectable_s` after its
    /// start, and the loop's stop must cross a link that delays every package by
    /// `link_delay_s`.
    Stop {
        reason: &'static [&'static str],
        detectable_s: f64,
        link_delay_s: f64,
    },
}

struct Row {
    spec: String,
    expect: Expect,
}

/// A silent camera link: the loop counts the stall bound, or it first learns that the arm's
/// RTDE watchdog (20 Hz) stopped the control program (both name the camera arm).
const SILENT: &[&str] = &["camera_arm_stalled", "camera_arm_program_stopped"];
const IMPLAUSIBLE: &[&str] = &[
    "core_implausible_measurement",
    "camera_arm_implausible_packages",
];

fn rows() -> Vec<Row> {
    let stall = f64::from(STALL_CYCLES) * 0.002;
    let r = |spec: &str, expect: Expect| Row {
        spec: spec.replace("START", &START_S.to_string()),
        expect,
    };
    let stop = |reason, detectable_s, link_delay_s| Expect::Stop {
        reason,
        detectable_s,
        link_delay_s,
    };
    vec![
        r("delay=10ms@START+1", Expect::Ride(&[])),
        r("delay=200ms@START+1", stop(SILENT, stall, 0.2)),
        r("jitter=5ms@START+2", Expect::Ride(&[])),
        r("stall@START+0.03", Expect::Ride(&[])),
        r("stall@START+0.3", stop(SILENT, stall, 0.0)),
        r("half-open@START", stop(SILENT, stall, 0.0)),
        r("rst@START", stop(&["camera_arm_connection_lost"], 0.0, 0.0)),
        r("segment@START+1", Expect::Ride(&[])),
        r("flip=actual_q/100@START+2", Expect::Ride(IMPLAUSIBLE)),
        r("flip=actual_qd/100@START+2", Expect::Ride(IMPLAUSIBLE)),
        r(
            "flip=actual_TCP_force/100@START+2",
            Expect::Ride(IMPLAUSIBLE),
        ),
        r("flip=robot_mode/100@START+2", Expect::Ride(IMPLAUSIBLE)),
    ]
}

fn run(spec: &str, seed: u64, loop_s: f64) -> SimRunSummary {
    let scene = Scene::load(SCENE).unwrap();
    let cfg = source::load_config(None).unwrap();
    let mut p = RunParams::new(
        ArmEndpoint::new(CAMERA_HOST),
        ArmEndpoint::new(GRASP_HOST),
        cfg,
    );
    p.duration = Some(loop_s);
    p.stall_cycles = STALL_CYCLES;
    p.miss_streak_limit = MISS_STREAK;
    let plan = FaultPlan::parse(spec, seed).unwrap();
    simworld::run_with(
        &scene,
        p,
        Some(FaultSetup {
            plan,
            arm: Which::Camera,
        }),
    )
    .unwrap()
    .summary
}

/// The run's command and clearance violations, and how many of them came while the arms were
/// inside `clearance_influence` (the core's clearance damper acting). The core limits a damped
/// command's acceleration too (`kinematics::limit_accel_pair`), so those count like any other;
/// they are shown apart only to say where a violation happened.
fn split_violations(s: &SimRunSummary) -> (u64, u64) {
    let f = s.fault_injection.as_ref().unwrap();
    let (c, m) = (&f.commands, &f.monitor);
    (
        c.speed_violations + c.accel_violations + m.clearance_violations + c.damped,
        c.damped,
    )
}

/// A row's verdict.
enum Verdict {
    Pass(String),
    /// Failed; `retry`: the cause may be the machine (a stop for a reason that is not the
    /// fault's), not the fault.
    Fail {
        why: String,
        retry: bool,
    },
}

/// What a row's run did, judged.
struct Judged {
    line: String,
    verdict: Verdict,
}

fn judge(row: &Row, s: &SimRunSummary, attempt: &str) -> Judged {
    let f = s.fault_injection.as_ref().unwrap();
    let m = &f.monitor;
    let late: u64 = s
        .run
        .packages
        .iter()
        .map(|p| p.cycles_without_package)
        .sum();
    let host_rejected: u64 = s
        .run
        .packages
        .iter()
        .map(|p| p.rejected_robot_mode + p.rejected_safety_mode + p.rejected_timestamp)
        .sum();
    let rest_ms = m.last_motion_s.map(|t| ((t - f.start_s) * 1e3).max(0.0));
    let stop_ms = m.last_driven_s.map(|t| ((t - f.start_s) * 1e3).max(0.0));
    // What the stop itself needs once it has reached the arms: the largest joint speed at
    // the arm's deceleration then (the loop's speedStop, or the program stop of the watchdog).
    // What the stop needs once it has reached the arms: the largest joint speed at the arm's
    // deceleration then (the loop's speedStop, or the program stop of the watchdog).
    let decel_ms = if m.stop_decel.is_finite() && m.stop_decel > 0.0 {
        m.stop_qd_max / m.stop_decel * 1e3
    } else {
        0.0
    };
    // The stop's duration in the emulators' own time (a paused machine adds wall time, not
    // arm time).
    let stop_to_rest_ms = m.stop_to_rest_emulator_s * 1e3;
    // The summary names the end (a fault, the duration, the pre-cut state) and the statistics
    // counted the cycles.
    let complete = s.run.cycles > 0
        && (s.run.fault.is_some() || s.run.reached_precut || s.run.duration_s >= 0.99 * LOOP_S);
    let c = &f.commands;
    let (violations, damped) = split_violations(s);
    let outcome = match &s.run.fault {
        None => format!(
            "rode through: {late} cycles without a new package, {} readings rejected by the core, {host_rejected} packages by the host",
            s.run.rejected_readings
        ),
        Some(code) => format!("stopped: `{code}`"),
    };
    let (expected, bound_ms) = match row.expect {
        Expect::Ride(&[]) => ("ride through".to_string(), None),
        Expect::Ride(ok) => (
            format!(
                "ride through, or stop: {}",
                ok.iter()
                    .map(|r| format!("`{r}`"))
                    .collect::<Vec<_>>()
                    .join(" / ")
            ),
            None,
        ),
        Expect::Stop {
            reason,
            detectable_s,
            link_delay_s,
        } => (
            format!(
                "stop: {}",
                reason
                    .iter()
                    .map(|r| format!("`{r}`"))
                    .collect::<Vec<_>>()
                    .join(" / ")
            ),
            Some((detectable_s + link_delay_s + STOP_BOUND_S) * 1e3),
        ),
    };
    let verdict = if violations > 0 {
        Verdict::Fail {
            why: format!("{violations} command/clearance violations: {c:?} {m:?}"),
            retry: false,
        }
    } else if !m.settled {
        Verdict::Fail {
            why: format!(
                "not at rest, or the link still held packages, {DRAIN_TIMEOUT_S} s after the loop ended"
            ),
            retry: false,
        }
    } else {
        match (row.expect, s.run.fault.as_deref()) {
            (Expect::Ride(_), None) => Verdict::Pass("rode through".into()),
            (Expect::Ride(ok), Some(code)) if ok.contains(&code) => {
                Verdict::Pass(format!("stopped with `{code}`"))
            }
            (Expect::Stop { reason, .. }, Some(code)) if reason.contains(&code) => {
                let (stop, rest) = (stop_ms.unwrap_or(0.0), rest_ms.unwrap_or(0.0));
                match bound_ms {
                    Some(b) if stop > b => Verdict::Fail {
                        why: format!(
                            "the stop reached both arms {stop:.0} ms after the start, bound {b:.0} ms"
                        ),
                        retry: false,
                    },
                    _ if stop_to_rest_ms > decel_ms + STOP_SLACK_MS => Verdict::Fail {
                        why: format!(
                            "from the stop to rest {stop_to_rest_ms:.0} ms of the arms' time, more than the {decel_ms:.0} ms of deceleration (at rest {rest:.0} ms after the start)"
                        ),
                        retry: false,
                    },
                    _ => Verdict::Pass(format!("stopped with `{code}`")),
                }
            }
            (Expect::Stop { reason, .. }, None) => Verdict::Fail {
                why: format!("rode through, expected a stop with {reason:?}"),
                retry: false,
            },
            (_, Some(code)) => Verdict::Fail {
                why: format!("stopped with `{code}`, not the fault's reason"),
                retry: true,
            },
        }
    };
    let verdict_text = match &verdict {
        Verdict::Pass(w) => format!("pass ({w}){attempt}"),
        Verdict::Fail { why, .. } => format!("**FAIL**: {why}{attempt}"),
    };
    let line = format!(
        "| {} | {} | {} ({} deadlines missed) | {} | {} | {} | {} | {} / {} / {:.2} / {:.2} / {} / {:.3} m | {} |",
        f.fault,
        expected,
        outcome,
        s.run.missed_deadlines,
        match (&s.run.fault, stop_ms, rest_ms) {
            (Some(_), Some(st), Some(r)) => format!(
                "{st:.0} ms / {r:.0} ms ({:.2} rad/s at {:.0} rad/s²: {stop_to_rest_ms:.0} ms of arm time)",
                m.stop_qd_max, m.stop_decel
            ),
            (Some(_), _, _) => "at rest already".into(),
            (None, _, _) => "–".into(),
        },
        match row.expect {
            Expect::Stop { detectable_s, .. } => format!("{:.0} ms", detectable_s * 1e3),
            Expect::Ride(_) => "–".into(),
        },
        bound_ms.map_or("–".into(), |b| format!("{b:.0} ms")),
        verdict_text,
        violations,
        c.speedj,
        c.max_speed_ratio,
        c.max_accel_ratio,
        damped,
        m.min_clearance_m,
        if complete { "yes" } else { "no" },
    );
    Judged { line, verdict }
}

const HEAD: &str = "| fault (camera arm's link) | expected | outcome | fault start → stop at both arms / both at rest (emulators; speed and deceleration when the stop arrived) | detectable after | bound | verdict | violations / speedj checked / max qd/qd_max / max Δqd/(qdd_max·dt) / of the violations, with the clearance damper acting / min clearance | stats and summary complete |\n|---|---|---|---|---|---|---|---|---|\n";

fn write_doc(section: &str) {
    let Ok(path) = std::env::var("PRECUT_RELIABILITY_DOC") else {
        return;
    };
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(path);
    let doc = std::fs::read_to_string(&path).unwrap();
    let (a, b) = (
        format!("<!-- {section} -->\n"),
        format!("<!-- /{section} -->"),
    );
    let i = doc.find(&a).unwrap() + a.len();
    let j = doc.find(&b).unwrap();
    let text = std::fs::read_to_string(table_path(section)).unwrap();
    std::fs::write(&path, format!("{}{}{}", &doc[..i], text, &doc[j..])).unwrap();
}

fn table_path(section: &str) -> std::path::PathBuf {
    let d = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("reliability");
    std::fs::create_dir_all(&d).unwrap();
    d.join(format!("{section}.md"))
}

#[test]
#[ignore = "real time, ≈ 2 min: run alone by tests/interop/run_faults.sh (a step of .ci/run)"]
fn every_fault_rides_through_within_the_limits_or_stops_with_its_reason() {
    let only: Vec<String> = std::env::var("PRECUT_FAULT_ROWS")
        .map(|v| v.split(',').map(str::to_owned).collect())
        .unwrap_or_default();
    let mut table = String::from(HEAD);
    let mut failed = Vec::new();
    for (k, row) in rows().iter().enumerate() {
        if !only.is_empty() && !only.iter().any(|w| row.spec.contains(w.as_str())) {
            continue;
        }
        let seed = 19 + k as u64;
        let mut j = judge(row, &run(&row.spec, seed, LOOP_S), "");
        // A stop for a reason not the fault's can be the machine's (a pause that silenced the
        // other arm's link): once more, same seed, and the table shows both.
        if let Verdict::Fail { why, retry: true } = &j.verdict {
            eprintln!("{} (retrying)", j.line);
            let first = format!("; 2nd run, the 1st failed: {why}");
            j = judge(row, &run(&row.spec, seed, LOOP_S), &first);
        }
        eprintln!("{}", j.line);
        writeln!(table, "{}", j.line).unwrap();
        if let Verdict::Fail { why, .. } = j.verdict {
            failed.push(format!("{}: {why}", row.spec));
        }
    }
    std::fs::write(table_path("table"), &table).unwrap();
    if only.is_empty() {
        write_doc("table");
    }
    assert!(failed.is_empty(), "{failed:#?}");
}

#[test]
#[ignore = "real time, ≥ 60 s: run alone by tests/interop/run_faults.sh (a step of .ci/run)"]
fn bit_flips_in_actual_q_at_one_per_thousand_never_give_an_unbounded_command() {
    let mut loop_s: f64 = 0.0;
    let mut damped = 0u64;
    let (mut flips, mut packages, mut rejected, mut violations) = (0u64, 0u64, 0u64, 0u64);
    // Which limit each violation broke, and the first one's command, for the failure message.
    let mut kinds = Vec::new();
    let mut runs = 0;
    let mut faults = Vec::new();
    // Until 60 s of loop time under flips (a run ends early at the pre-cut state).
    while loop_s < 60.0 && runs < 10 {
        let s = run(
            "flip=actual_q/1000@0+1000",
            1000 + runs,
            (62.0 - loop_s).max(5.0),
        );
        runs += 1;
        let f = s.fault_injection.as_ref().unwrap();
        loop_s += s.run.cycles as f64 * 0.002;
        flips += f.flips;
        let (v, d) = split_violations(&s);
        if v > 0 {
            kinds.push(format!(
                "run {runs}: {} over qd_max, {} over qdd_max·dt, {} samples below clearance_stop; first {:?}",
                f.commands.speed_violations,
                f.commands.accel_violations,
                f.monitor.clearance_violations,
                f.commands.first_violation
            ));
        }
        damped += d;
        packages += f.packages;
        rejected += u64::from(s.run.rejected_readings);
        violations += v;
        if let Some(c) = &s.run.fault {
            faults.push(c.clone());
        }
    }
    let line = format!(
        "| bit flips in actual_q, 1 per 1,000 packages | {runs} | {loop_s:.1} s | {packages} | {flips} | {rejected} | {violations} ({damped} of them with the clearance damper acting) | {} |\n",
        if faults.is_empty() { "none".into() } else { faults.join(", ") }
    );
    eprint!("{line}");
    let text = format!("| fault | runs | loop time | packages | flips | readings rejected by the core | violations | stops |\n|---|---|---|---|---|---|---|---|\n{line}");
    std::fs::write(table_path("flips"), text).unwrap();
    write_doc("flips");
    assert_eq!(violations, 0, "{kinds:#?}");
    assert!(
        loop_s >= 60.0,
        "only {loop_s} s of loop time: stops {faults:?}"
    );
}
