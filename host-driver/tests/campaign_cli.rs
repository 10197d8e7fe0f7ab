//! `precut campaign` as a user runs it: a small plan on the real simulator (2 s of simulated
//! time per task, every perturbation factor) gives byte-identical results with `--jobs 1`,
//! `--jobs 2` interrupted by SIGINT and resumed, and two shards; an interrupted run resumed to
//! completion with no task lost or run twice (counted exactly with the test-only fake runner);
//! a crash recorded; malformed input named by its line. `tests/interop/run_ray_campaign.sh`
//! compares the same plan with Ray. Every child has a hard time limit.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_precut");

const PERTURB: &str = r#"{
  "scenes": ["mockup-vine", "open-stem"],
  "seeds": 4,
  "sweep_seeds": 2,
  "joint": { "samples": 2, "seed": 5 },
  "factors": {
    "depth_noise_scale": [2, 10],
    "hand_eye_translation_m": [0.005, 0.02],
    "tear_force_scale": [0.25, 0.5],
    "command_latency_extra_cycles": [1, 5]
  }
}"#;

/// Every factor at one level that acts within 2 s of simulated time where it can, on the
/// mock-up; 4 nominal seeds on two scenes and 2 joint samples each: 24 tasks of 2 s.
const PERTURB_REAL: &str = include_str!("../../fixtures/campaign/every-factor-2s.json");

fn tmp(tag: &str) -> PathBuf {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    let d = std::env::temp_dir().join(format!(
        "precut-campaign-it-{}-{tag}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Waits for `child` at most `limit`, killing it (by PID) when it overstays.
fn wait_limited(mut child: Child, limit: Duration) -> Output {
    let start = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!("precut overstayed {limit:?}: {out:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Starts `precut args` with its output captured.
fn spawn(args: &[&str]) -> Child {
    Command::new(BIN)
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

fn precut(args: &[&str]) -> Output {
    wait_limited(spawn(args), Duration::from_secs(120))
}

fn make_plan(dir: &Path) -> (PathBuf, usize) {
    make_plan_of(dir, PERTURB)
}

fn make_plan_of(dir: &Path, perturb_json: &str) -> (PathBuf, usize) {
    let perturb = dir.join("perturb.json");
    std::fs::write(&perturb, perturb_json).unwrap();
    let plan = dir.join("plan.jsonl");
    let out = precut(&[
        "campaign",
        "plan",
        "--perturb",
        perturb.to_str().unwrap(),
        "--out",
        plan.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{out:?}");
    let n = std::fs::read_to_string(&plan).unwrap().lines().count();
    assert!(n >= 24);
    (plan, n)
}

fn results(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir.join("results"))
        .map(|rd| {
            rd.map(|e| {
                let e = e.unwrap();
                (
                    e.file_name().to_string_lossy().into_owned(),
                    std::fs::read(e.path()).unwrap(),
                )
            })
            .collect()
        })
        .unwrap_or_default()
}

/// `campaign run --plan plan --out out` and `more`.
fn run_args<'a>(plan: &'a str, out: &'a str, more: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec!["campaign", "run", "--plan", plan, "--out", out];
    v.extend_from_slice(more);
    v
}

/// Sends SIGINT to `child` once `dir` holds `k` results, then waits for it.
fn interrupt_after(child: Child, dir: &Path, k: usize) -> Output {
    let start = Instant::now();
    while results(dir).len() < k && start.elapsed() < Duration::from_secs(300) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let kill = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    wait_limited(child, Duration::from_secs(120))
}

#[test]
fn real_simulator_results_are_identical_with_jobs_1_jobs_2_interrupted_and_two_shards() {
    let d = tmp("real");
    let (plan, n) = make_plan_of(&d, PERTURB_REAL);
    assert_eq!(n, 26);
    let plan_s = plan.to_str().unwrap();
    let dirs: Vec<PathBuf> = ["j1", "j2", "sh"].iter().map(|x| d.join(x)).collect();
    let ds: Vec<&str> = dirs.iter().map(|x| x.to_str().unwrap()).collect();
    let long = Duration::from_secs(600);
    let j1 = wait_limited(spawn(&run_args(plan_s, ds[0], &["--jobs", "1"])), long);
    assert!(j1.status.success(), "{j1:?}");
    let reference = results(&dirs[0]);
    assert_eq!(reference.len(), n);
    // --jobs 2, interrupted by SIGINT once 6 results are in, then the same command again.
    let j2_args = run_args(plan_s, ds[1], &["--jobs", "2"]);
    let first = interrupt_after(spawn(&j2_args), &dirs[1], 6);
    assert_eq!(first.status.code(), Some(130), "{first:?}");
    let done_first = results(&dirs[1]);
    assert!(done_first.len() >= 6 && done_first.len() < n);
    let second = wait_limited(spawn(&j2_args), long);
    assert!(second.status.success(), "{second:?}");
    let stats: serde_json::Value = serde_json::from_slice(&second.stdout).unwrap();
    assert_eq!(
        stats["already_done"].as_u64(),
        Some(done_first.len() as u64)
    );
    assert_eq!(stats["ran"].as_u64(), Some((n - done_first.len()) as u64));
    assert_eq!(
        results(&dirs[1]),
        reference,
        "--jobs 2 (interrupted) vs --jobs 1"
    );
    for i in 0..2 {
        let shard = format!("{i}/2");
        let r = wait_limited(
            spawn(&run_args(
                plan_s,
                ds[2],
                &["--jobs", "1", "--shard", &shard],
            )),
            long,
        );
        assert!(r.status.success(), "{r:?}");
    }
    assert_eq!(results(&dirs[2]), reference, "two shards vs --jobs 1");
    // What the results hold: the simulator's summary without wall-clock fields, and every
    // factor that can act within 2 s changes the run of seed 1 on the mock-up.
    let parsed: Vec<serde_json::Value> = reference
        .values()
        .map(|b| serde_json::from_slice(b).unwrap())
        .collect();
    let nominal = parsed
        .iter()
        .find(|r| r["scene"] == "mockup-vine" && r["factor"] == "nominal" && r["seed"] == 1)
        .unwrap();
    for r in &parsed {
        assert_eq!(r["crashed"], false, "{r}");
        assert_eq!(r["duration_s"], 2.0);
        let s = &r["summary"];
        assert!(s.get("wall_time_s").is_none() && s.get("speed_vs_real_time").is_none());
        // The cap holds: no task simulates more than 2 s.
        assert!(s["sim_time_s"].as_f64().unwrap() <= 2.0 + 1e-9, "{r}");
        assert_eq!(r["reached_precut"], false, "{r}");
    }
    for f in [
        "depth_noise_scale",
        "capture_latency_extra_s",
        "dropped_frame_rate",
        "joint_noise_extra_rad",
        "hand_eye_translation_m",
        "hand_eye_rotation_rad",
        "command_latency_extra_cycles",
    ] {
        let r = parsed.iter().find(|r| r["factor"] == f).unwrap();
        assert_ne!(r["summary"], nominal["summary"], "{f} changed nothing");
    }
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn sigint_then_rerun_completes_with_no_task_lost_or_run_twice() {
    let d = tmp("sigint");
    let (plan, n) = make_plan(&d);
    let out = d.join("out");
    let log = d.join("executions.log");
    let log_arg = format!("--fake-log={}", log.display());
    let (plan_s, out_s) = (plan.to_str().unwrap(), out.to_str().unwrap());
    let args = run_args(
        plan_s,
        out_s,
        &[
            "--jobs",
            "2",
            "--fake-runner",
            "--fake-delay-ms=150",
            &log_arg,
        ],
    );
    let child = spawn(&args);
    // Interrupt once some results are in (44 tasks × 150 ms / 2 jobs ≈ 3.3 s in all).
    let first = interrupt_after(child, &out, 4);
    assert_eq!(first.status.code(), Some(130), "{first:?}");
    let stats: serde_json::Value = serde_json::from_slice(&first.stdout).unwrap();
    assert_eq!(stats["interrupted"], true);
    let after_first = results(&out).len();
    assert!(after_first >= 4 && after_first < n, "{after_first} of {n}");
    assert_eq!(stats["ran"].as_u64(), Some(after_first as u64));
    // No half-written file is left where a result belongs.
    let second = precut(&args);
    assert!(second.status.success(), "{second:?}");
    let stats: serde_json::Value = serde_json::from_slice(&second.stdout).unwrap();
    assert_eq!(stats["already_done"].as_u64(), Some(after_first as u64));
    assert_eq!(stats["ran"].as_u64(), Some((n - after_first) as u64));
    let got = results(&out);
    assert_eq!(got.len(), n);
    // Every task printed its result exactly once over both runs: the tasks killed by the
    // interrupt had not printed theirs, and no finished task was run again.
    let log = std::fs::read_to_string(&log).unwrap();
    let mut ids: Vec<&str> = log.lines().collect();
    assert_eq!(ids.len(), n, "{log}");
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), n);
    // The same bytes as an uninterrupted run.
    let reference = d.join("ref");
    let r = precut(&run_args(
        plan_s,
        reference.to_str().unwrap(),
        &["--jobs", "1", "--fake-runner"],
    ));
    assert!(r.status.success(), "{r:?}");
    assert_eq!(results(&reference), got);
    // And the report covers all of them.
    let rep = precut(&["campaign", "report", out.to_str().unwrap()]);
    assert!(rep.status.success(), "{rep:?}");
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["tasks"].as_u64(), Some(n as u64));
    assert_eq!(report["missing"].as_u64(), Some(0));
    assert!(out.join("plots/precut_time.png").is_file());
    assert!(out.join("plots/success_vs_depth_noise_scale.png").is_file());
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn malformed_plan_or_perturbation_file_names_the_line_and_writes_nothing() {
    let d = tmp("bad");
    let (plan, _) = make_plan(&d);
    let text = std::fs::read_to_string(&plan).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[6] = lines[6].replace("\"seed\":", "\"seed\":\"x\",\"s\":");
    let bad = d.join("bad.jsonl");
    std::fs::write(&bad, lines.join("\n")).unwrap();
    let out = d.join("out");
    let r = precut(&run_args(
        bad.to_str().unwrap(),
        out.to_str().unwrap(),
        &["--fake-runner"],
    ));
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("bad.jsonl line 7, column"), "{err}");
    assert!(!out.exists(), "nothing may be written on a bad plan");
    assert!(r.stdout.is_empty());

    let perturb = d.join("p.json");
    std::fs::write(&perturb, PERTURB.replace("[0.25, 0.5]", "[0.25, -0.5]")).unwrap();
    let plan2 = d.join("plan2.jsonl");
    let r = precut(&[
        "campaign",
        "plan",
        "--perturb",
        perturb.to_str().unwrap(),
        "--out",
        plan2.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains("p.json line 9: tear_force_scale[1] must be in (0, 1000], got -0.5"),
        "{err}"
    );
    assert!(!plan2.exists());
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn run_task_records_a_crash_and_isolate_turns_an_abort_into_a_result() {
    let d = tmp("task");
    let (plan, _) = make_plan(&d);
    let line = std::fs::read_to_string(&plan)
        .unwrap()
        .lines()
        .next()
        .unwrap()
        .to_string();
    let id: String = serde_json::from_str::<serde_json::Value>(&line).unwrap()["id"]
        .as_str()
        .unwrap()
        .into();
    let crash_arg = format!("--fake-crash={id}");
    let r = precut(&[
        "campaign",
        "run-task",
        &line,
        "--isolate",
        "--fake-runner",
        &crash_arg,
    ]);
    assert!(r.status.success(), "{r:?}");
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(v["crashed"], true);
    assert_eq!(v["reason"], "crashed: killed by signal 6");
    let r = precut(&["campaign", "run-task", &line, "--record-crash", "x"]);
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(
        (v["reason"].as_str(), v["id"].as_str()),
        (Some("crashed: x"), Some(id.as_str()))
    );
    let r = precut(&["campaign", "run-task", "{\"id\":1}"]);
    assert_eq!(r.status.code(), Some(2));
    let _ = std::fs::remove_dir_all(d);
}
