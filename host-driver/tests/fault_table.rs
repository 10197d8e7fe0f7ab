//! Faults in the field: every fault of the proxy ([`precut_host::faultnet`]) at one level on the
//! camera arm's link of `precut run --sim mockup-vine` (the real-time loop against two
//! emulators on 127.0.0.1/127.0.0.2), seeded, and bit flips in `actual_q` at 1 per 1,000
//! packages for 60 s of loop time. Each row must ride through with every command within
//! qd_max, qdd_max and the clearance (as the emulators saw them), or stop both arms with its
//! named reason within 100 ms of the fault becoming detectable.
//!
//! Real time on a shared 2-core machine: run one at a time by `tests/interop/run_faults.sh`
//! (a step of `.ci/run`), which also writes `docs/reliability.md`'s table from these runs
//! (`PRECUT_RELIABILITY_DOC=docs/reliability.md`).

use std::fmt::Write as _;

use precut_host::faultnet::FaultPlan;
use precut_host::rt::r#loop::{ArmEndpoint, RunParams, Which};
use precut_host::rt::simworld::{self, FaultSetup, SimRunSummary, CAMERA_HOST, GRASP_HOST};
use precut_host::rt::source;
use precut_host::sim::scene::Scene;

const SCENE: &str = "mockup-vine";
/// The fault starts this long after the loop's first cycle [s], and the loop runs this long [s].
const START_S: f64 = 2.0;
const LOOP_S: f64 = 5.0;
/// The link's stall bound in the tests (`--stall-cycles`): 25 cycles = 50 ms. The default
/// (10 = 20 ms) trips on a whole-VM pause of the shared CI machine with no fault injected.
const STALL_CYCLES: u32 = 25;
/// The stop bound of the acceptance: both arms at rest within this of the fault becoming
/// detectable [s].
const REST_BOUND_S: f64 = 0.100;

/// One row: the fault and when it becomes detectable after its start [s] (None: not by
/// time — a flip is detected at the package it hits, or never).
struct Row {
    spec: String,
    detectable_after_s: Option<f64>,
}

fn rows() -> Vec<Row> {
    let stall = f64::from(STALL_CYCLES) * 0.002;
    let r = |spec: &str, d: Option<f64>| Row {
        spec: spec.replace("START", &START_S.to_string()),
        detectable_after_s: d,
    };
    vec![
        r("delay=10ms@START+1", None),
        r("delay=100ms@START+1", Some(stall)),
        r("jitter=5ms@START+2", None),
        r("stall@START+0.03", None),
        r("stall@START+0.3", Some(stall)),
        r("half-open@START", Some(stall)),
        r("rst@START", Some(0.0)),
        r("segment@START+1", None),
        r("flip=actual_q/100@START+2", None),
        r("flip=actual_qd/100@START+2", None),
        r("flip=actual_TCP_force/100@START+2", None),
        r("flip=robot_mode/100@START+2", None),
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

/// What a row's run did, judged.
struct Judged {
    line: String,
    ok: Result<(), String>,
}

fn judge(row: &Row, s: &SimRunSummary) -> Judged {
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
    // The summary names the end (a fault, the duration, the pre-cut state) and the statistics
    // counted the cycles.
    let complete = s.run.cycles > 0
        && (s.run.fault.is_some() || s.run.reached_precut || s.run.duration_s >= 0.99 * LOOP_S);
    let c = &f.commands;
    let violations = c.speed_violations + c.accel_violations + m.clearance_violations;
    let at_rest = s
        .camera_arm_qd_end
        .iter()
        .chain(&s.grasp_arm_qd_end)
        .all(|v| *v == 0.0);
    let outcome = match &s.run.fault {
        None => format!(
            "rode through: {late} cycles without a new package, {} readings rejected by the core, {host_rejected} packages by the host",
            s.run.rejected_readings
        ),
        Some(code) => format!("stopped: `{code}`"),
    };
    let ok = if violations > 0 {
        Err(format!(
            "{violations} command/clearance violations: {c:?} {m:?}"
        ))
    } else if !at_rest {
        Err("an arm still moves after the run".into())
    } else {
        match (&s.run.fault, row.detectable_after_s) {
            (None, _) => Ok(()),
            (Some(_), Some(d)) => match rest_ms {
                Some(r) if r / 1e3 > d + REST_BOUND_S => Err(format!(
                    "at rest {r:.0} ms after the start, detectable at {:.0} ms: more than {:.0} ms",
                    d * 1e3,
                    REST_BOUND_S * 1e3
                )),
                _ => Ok(()),
            },
            // A stop on a flip must name its reason (it does: the code) — a safe false stop.
            (Some(_), None) => Ok(()),
        }
    };
    let line = format!(
        "| {} | {} | {} | {} | {} / {} / {:.2} / {:.2} / {:.3} m | {} |",
        f.fault,
        outcome,
        match (&s.run.fault, rest_ms) {
            (Some(_), Some(r)) => format!("{r:.0} ms"),
            (Some(_), None) => "at rest already".into(),
            (None, _) => "–".into(),
        },
        row.detectable_after_s
            .map_or("–".into(), |d| format!("{:.0} ms", d * 1e3)),
        violations,
        c.speedj,
        c.max_speed_ratio,
        c.max_accel_ratio,
        m.min_clearance_m,
        if complete { "yes" } else { "no" },
    );
    Judged { line, ok }
}

const HEAD: &str = "| fault (camera arm's link) | outcome | fault start → both arms at rest (emulators) | detectable after | violations / speedj checked / max qd/qd_max / max Δqd/(qdd_max·dt) / min clearance | stats and summary complete |\n|---|---|---|---|---|---|\n";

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
    let mut table = String::from(HEAD);
    let mut failed = Vec::new();
    for (k, row) in rows().iter().enumerate() {
        let s = run(&row.spec, 19 + k as u64, LOOP_S);
        let j = judge(row, &s);
        eprintln!("{}", j.line);
        writeln!(table, "{}", j.line).unwrap();
        if let Err(e) = j.ok {
            failed.push(format!("{}: {e}", row.spec));
        }
    }
    std::fs::write(table_path("table"), &table).unwrap();
    write_doc("table");
    assert!(failed.is_empty(), "{failed:#?}");
}

#[test]
#[ignore = "real time, ≥ 60 s: run alone by tests/interop/run_faults.sh (a step of .ci/run)"]
fn bit_flips_in_actual_q_at_one_per_thousand_never_give_an_unbounded_command() {
    let mut loop_s: f64 = 0.0;
    let mut worst: f64 = 0.0;
    let (mut flips, mut packages, mut rejected, mut violations) = (0u64, 0u64, 0u64, 0u64);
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
        let m = &f.monitor;
        loop_s += s.run.cycles as f64 * 0.002;
        flips += f.flips;
        worst = worst.max(f.commands.max_accel_ratio);
        packages += f.packages;
        rejected += u64::from(s.run.rejected_readings);
        violations +=
            f.commands.speed_violations + f.commands.accel_violations + m.clearance_violations;
        if let Some(c) = &s.run.fault {
            faults.push(c.clone());
        }
    }
    let line = format!(
        "| bit flips in actual_q, 1 per 1,000 packages | {runs} | {loop_s:.1} s | {packages} | {flips} | {rejected} | {violations} (max Δqd/(qdd_max·dt) {worst:.2}) | {} |\n",
        if faults.is_empty() { "none".into() } else { faults.join(", ") }
    );
    eprint!("{line}");
    let text = format!("| fault | runs | loop time | packages | flips | readings rejected by the core | violations | stops |\n|---|---|---|---|---|---|---|---|\n{line}");
    std::fs::write(table_path("flips"), text).unwrap();
    write_doc("flips");
    assert_eq!(violations, 0);
    assert!(
        loop_s >= 60.0,
        "only {loop_s} s of loop time: stops {faults:?}"
    );
}
