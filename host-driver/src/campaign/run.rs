//! Running a plan: a pool of worker threads, one result file per task, resumable, shardable.
//!
//! Layout of the output folder DIR (the same whichever executor — this pool, a Slurm array of
//! shards, or `tools/campaign_ray.py` — wrote it):
//! * `DIR/plan.jsonl` — a byte copy of the plan; a later run into DIR must use the same plan;
//! * `DIR/results/<id>.json` — one task's [`TaskResult`], one JSON line, written through a
//!   temporary file in `DIR/tmp/` and a rename, so that it is whole or absent; it holds nothing
//!   that depends on the machine, the executor or the clock, so results compare byte for byte;
//! * `DIR/timing/<id>.json` — what does depend on them (wall time, executor), and
//!   `DIR/timing/<id>.stderr` for a crashed task: never compared.
//!
//! A task whose result file exists is done: a restarted run skips it, so an interrupted run
//! loses none (an interrupted task has no result and runs again) and duplicates none.

use std::io::{Read as _, Write as _};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

use super::plan::{self, Perturbation, Task};

/// The result of one task: `DIR/results/<id>.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskResult {
    pub id: String,
    pub scene: String,
    pub seed: u64,
    /// The task's duration cap [s] (absent: the scene's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<f64>,
    pub factor: String,
    pub level: Option<f64>,
    pub perturbation: Perturbation,
    /// The task's hardware profile (absent: `ideal`).
    #[serde(default, skip_serializing_if = "super::plan::is_ideal")]
    pub hardware: crate::sim::scene::Hardware,
    /// Whether the run reached the pre-cut state.
    pub reached_precut: bool,
    /// Why the run ended (the simulator's reason, or `crashed: …`).
    pub reason: String,
    /// When the pre-cut state was reached [s of simulated time].
    pub precut_time_s: Option<f64>,
    /// The task did not produce a result of its own (the process died, printed garbage, timed
    /// out or panicked): `reason` says how.
    pub crashed: bool,
    /// The simulator's summary without its wall-clock fields (`null` when crashed).
    pub summary: Option<serde_json::Value>,
}

/// Prefix of the reason of a crashed task.
pub const CRASHED: &str = "crashed: ";

impl TaskResult {
    /// The result of `task` with the task's identity copied in and the outcome given;
    /// `reached_precut` is whether `precut_time_s` is known.
    fn of(
        task: &Task,
        reason: String,
        precut_time_s: Option<f64>,
        crashed: bool,
        summary: Option<serde_json::Value>,
    ) -> TaskResult {
        TaskResult {
            id: task.id.clone(),
            scene: task.scene.clone(),
            seed: task.seed,
            duration_s: task.duration_s,
            factor: task.factor.clone(),
            level: task.level,
            perturbation: task.perturbation,
            hardware: task.hardware,
            reached_precut: precut_time_s.is_some(),
            reason,
            precut_time_s,
            crashed,
            summary,
        }
    }

    /// The result recorded for `task` when it produced none of its own.
    pub fn crashed(task: &Task, why: &str) -> TaskResult {
        TaskResult::of(task, format!("{CRASHED}{why}"), None, true, None)
    }

    /// One JSON line with its `\n`: the bytes of the result file and of `run-task`'s stdout.
    pub fn to_line(&self) -> String {
        let mut s = serde_json::to_string(self).unwrap_or_default();
        s.push('\n');
        s
    }

    /// Whether this is a result of `task` (same id, scene, seed, factor, level, perturbation).
    pub fn is_of(&self, task: &Task) -> bool {
        self.id == task.id
            && self.scene == task.scene
            && self.seed == task.seed
            && self.duration_s == task.duration_s
            && self.factor == task.factor
            && self.level == task.level
            && self.perturbation == task.perturbation
            && self.hardware == task.hardware
    }
}

/// Checks the bytes a task printed: one JSON line, a [`TaskResult`] of `task`. The checks are
/// the ones `tools/campaign_ray.py` makes too, so both executors record the same crashes.
pub fn check_result_bytes(task: &Task, bytes: &[u8]) -> Result<TaskResult, String> {
    let text = std::str::from_utf8(bytes).map_err(|_| "not UTF-8".to_string())?;
    let line = text
        .strip_suffix('\n')
        .filter(|l| !l.contains('\n'))
        .ok_or_else(|| "not exactly one line".to_string())?;
    let r: TaskResult = serde_json::from_str(line).map_err(|e| plan::json_message(&e))?;
    if !r.is_of(task) {
        return Err("the result is not of this task".into());
    }
    Ok(r)
}

/// What a runner did with a task.
#[derive(Clone, Debug, PartialEq)]
pub enum Ran {
    /// A result to record (also for a task that crashed).
    Done(Box<TaskResult>),
    /// The run is being interrupted: record nothing, the task runs again next time.
    Interrupted,
}

/// Runs one task. Called from several worker threads at once.
pub trait TaskRunner: Sync {
    fn run(&self, task: &Task) -> Ran;
}

impl<F: Fn(&Task) -> TaskResult + Sync> TaskRunner for F {
    fn run(&self, task: &Task) -> Ran {
        Ran::Done(Box::new(self(task)))
    }
}

/// Runs every task as a child process `EXE campaign run-task [ARGS]` with the task line on its
/// stdin — the same command the Ray driver runs — so a crash of one task (abort, stack
/// overflow, out of memory) is recorded as that task's failure and ends nothing else.
///
/// Children get their own process group, so a Ctrl-C on the terminal reaches only this
/// process; it then kills its children by PID ([`std::process::Child::kill`]) and records
/// nothing for them.
pub struct ProcessRunner<'a> {
    pub exe: PathBuf,
    /// Extra arguments after `campaign run-task`.
    pub args: Vec<String>,
    /// Where the children's stdout/stderr go while they run (`DIR/tmp`).
    pub tmp: PathBuf,
    /// A child still running after this long is killed and recorded as crashed.
    pub timeout: Duration,
    /// Set by SIGINT/SIGTERM.
    pub stop: &'a AtomicBool,
    /// Where to keep the stderr of a crashed task as `<id>.stderr` (`DIR/timing`), if at all.
    pub keep_stderr: Option<PathBuf>,
}

/// How often a worker looks at its child and at the stop flag.
const POLL: Duration = Duration::from_millis(10);

impl ProcessRunner<'_> {
    fn run_child(&self, task: &Task) -> Result<Ran> {
        use std::os::unix::process::CommandExt as _;
        use std::process::{Command, Stdio};
        let k = TMP_COUNTER.fetch_add(1, Ordering::Relaxed);
        let pid = std::process::id();
        let out_path = self.tmp.join(format!("{}.{pid}.{k}.stdout", task.id));
        let err_path = self.tmp.join(format!("{}.{pid}.{k}.stderr", task.id));
        let out = std::fs::File::create(&out_path)
            .with_context(|| format!("cannot create {}", out_path.display()))?;
        let err = std::fs::File::create(&err_path)
            .with_context(|| format!("cannot create {}", err_path.display()))?;
        let mut child = Command::new(&self.exe)
            .args(["campaign", "run-task"])
            .args(&self.args)
            .stdin(Stdio::piped())
            .stdout(out)
            .stderr(err)
            .process_group(0)
            .spawn()
            .with_context(|| format!("cannot start {}", self.exe.display()))?;
        if let Some(mut stdin) = child.stdin.take() {
            // A child that dies before reading its stdin is recorded by its exit status.
            let _ = stdin.write_all(task.to_line().as_bytes());
        }
        let start = Instant::now();
        let status = loop {
            if let Some(s) = child.try_wait().context("waiting for a task")? {
                break Some(s);
            }
            if self.stop.load(Ordering::SeqCst) {
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
            if start.elapsed() > self.timeout {
                let _ = child.kill();
                let _ = child.wait();
                let _ = std::fs::remove_file(&out_path);
                let _ = std::fs::remove_file(&err_path);
                return Ok(Ran::Done(Box::new(TaskResult::crashed(
                    task,
                    &format!("timed out after {} s", self.timeout.as_secs_f64()),
                ))));
            }
            std::thread::sleep(POLL);
        };
        let mut stdout = Vec::new();
        let read = std::fs::File::open(&out_path).and_then(|mut f| f.read_to_end(&mut stdout));
        let _ = std::fs::remove_file(&out_path);
        // A child ended by SIGTERM or SIGINT was stopped from outside, not by its task: a job's
        // shutdown (Slurm's scancel, preemption, time limit) signals every process of the job,
        // this one too, in no set order. Recorded as nothing, like an interrupt: it runs again.
        let status =
            status.filter(|s| !matches!(exit_of(s), Exit::Signal(libc::SIGTERM | libc::SIGINT)));
        let Some(status) = status else {
            let _ = std::fs::remove_file(&err_path);
            return Ok(Ran::Interrupted);
        };
        read.with_context(|| format!("cannot read {}", out_path.display()))?;
        let result = classify(task, exit_of(&status), &stdout);
        match &self.keep_stderr {
            // For people: why it crashed (not part of the compared results).
            Some(dir) if result.crashed => {
                let _ = std::fs::rename(&err_path, dir.join(format!("{}.stderr", task.id)));
            }
            // `run-task --isolate`: pass the child's stderr on (the Ray driver keeps its tail).
            None if result.crashed => {
                if let Ok(bytes) = std::fs::read(&err_path) {
                    let tail = &bytes[bytes.len().saturating_sub(4000)..];
                    let _ = std::io::stderr().write_all(tail);
                }
                let _ = std::fs::remove_file(&err_path);
            }
            _ => {
                let _ = std::fs::remove_file(&err_path);
            }
        }
        Ok(Ran::Done(Box::new(result)))
    }
}

/// How a child ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Exit {
    Code(i32),
    Signal(i32),
}

fn exit_of(s: &std::process::ExitStatus) -> Exit {
    use std::os::unix::process::ExitStatusExt as _;
    match (s.code(), s.signal()) {
        (Some(c), _) => Exit::Code(c),
        (None, Some(sig)) => Exit::Signal(sig),
        (None, None) => Exit::Code(-1),
    }
}

/// The result of a child that ended with `exit` after printing `stdout`. The reasons are the
/// ones `tools/campaign_ray.py` writes (it asks `run-task --record-crash` to format them).
pub fn classify(task: &Task, exit: Exit, stdout: &[u8]) -> TaskResult {
    match exit {
        Exit::Code(0) => match check_result_bytes(task, stdout) {
            Ok(r) => r,
            Err(_) => TaskResult::crashed(task, "invalid result on stdout"),
        },
        Exit::Code(c) => TaskResult::crashed(task, &format!("exit code {c}")),
        Exit::Signal(s) => TaskResult::crashed(task, &format!("killed by signal {s}")),
    }
}

impl TaskRunner for ProcessRunner<'_> {
    fn run(&self, task: &Task) -> Ran {
        match self.run_child(task) {
            Ok(r) => r,
            // The child could not even be started (or its output read): a failure of the
            // task, recorded, never dropped.
            Err(e) => Ran::Done(Box::new(TaskResult::crashed(task, &format!("{e:#}")))),
        }
    }
}

/// Options of the test-only stand-in for the simulator.
#[derive(Clone, Debug, Default)]
pub struct FakeOptions {
    /// Sleep this long per task [ms] (so that an interrupt lands mid-run).
    pub delay_ms: u64,
    /// Tasks whose process aborts.
    pub crash_ids: Vec<String>,
    /// Tasks whose process prints garbage.
    pub garbage_ids: Vec<String>,
    /// Append `<id>\n` to this file when a task's result is printed.
    pub log: Option<PathBuf>,
}

/// A deterministic stand-in for the simulator, **for the executors' tests only** (pool,
/// shards, resume, Ray): the outcome is a hash of the task, not a model of anything.
pub fn fake_result(task: &Task) -> TaskResult {
    let h = plan::fnv1a(&[task.id.as_bytes(), task.perturbation_bytes().as_bytes()]);
    let severe =
        task.perturbation.depth_noise_scale > 8.0 || task.perturbation.tear_force_scale < 0.3;
    let reached = !h.is_multiple_of(10) && !severe;
    let reason = if reached {
        "pre-cut state reached"
    } else if severe {
        "fake: severe perturbation"
    } else {
        "fake: unlucky hash"
    };
    TaskResult::of(
        task,
        reason.into(),
        reached.then(|| 5.0 + (h % 1000) as f64 / 100.0),
        false,
        Some(serde_json::json!({ "fake": true, "hash": h % 1_000_000 })),
    )
}

impl Task {
    fn perturbation_bytes(&self) -> String {
        serde_json::to_string(&self.perturbation).unwrap_or_default()
    }
}

/// Which tasks of the plan this run takes: every `n`-th from `i` (0-based, `i < n`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub i: usize,
    pub n: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Shard, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("--shard {s:?}: expected I/N, e.g. 0/4"))?;
        let i: usize = i
            .parse()
            .map_err(|_| format!("--shard {s:?}: I is not a whole number"))?;
        let n: usize = n
            .parse()
            .map_err(|_| format!("--shard {s:?}: N is not a whole number"))?;
        if n == 0 || i >= n {
            return Err(format!("--shard {s:?}: need 0 <= I < N"));
        }
        Ok(Shard { i, n })
    }
}

/// How to run a plan.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Worker threads (>= 1).
    pub jobs: usize,
    pub shard: Option<Shard>,
    /// Draw a progress bar on stderr.
    pub progress: bool,
    /// Written into `timing/<id>.json` ("local", "ray", …).
    pub executor: String,
}

/// What a run did.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RunStats {
    /// Tasks in the plan.
    pub planned: usize,
    /// Tasks of this shard.
    pub in_shard: usize,
    /// Of those, already done before this run.
    pub already_done: usize,
    /// Results this run recorded.
    pub ran: usize,
    /// Of those, not reaching the pre-cut state (crashes included).
    pub failed: usize,
    /// Of those, crashed.
    pub crashed: usize,
    /// Tasks of this shard still without a result (interrupted).
    pub remaining: usize,
    pub interrupted: bool,
    pub wall_time_s: f64,
}

/// The paths of an output folder.
#[derive(Clone, Debug)]
pub struct Layout {
    pub dir: PathBuf,
}

impl Layout {
    pub fn plan(&self) -> PathBuf {
        self.dir.join("plan.jsonl")
    }
    pub fn results(&self) -> PathBuf {
        self.dir.join("results")
    }
    pub fn result(&self, id: &str) -> PathBuf {
        self.results().join(format!("{id}.json"))
    }
    pub fn timing(&self, id: &str) -> PathBuf {
        self.dir.join("timing").join(format!("{id}.json"))
    }
    pub fn tmp(&self) -> PathBuf {
        self.dir.join("tmp")
    }

    /// Creates the folders and copies the plan, or checks that DIR holds this plan already.
    pub fn prepare(&self, plan_bytes: &[u8]) -> Result<()> {
        for d in [self.results(), self.dir.join("timing"), self.tmp()] {
            std::fs::create_dir_all(&d)
                .with_context(|| format!("cannot create {}", d.display()))?;
        }
        match std::fs::read(self.plan()) {
            Ok(existing) if existing == plan_bytes => Ok(()),
            Ok(_) => bail!(
                "{} holds a different plan: use another output folder (or the same plan)",
                self.plan().display()
            ),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                write_atomic(&self.tmp(), &self.plan(), plan_bytes)
            }
            Err(e) => Err(e).with_context(|| format!("cannot read {}", self.plan().display())),
        }
    }

    /// Whether `task` has a result; a result file that is not of this task is an error.
    pub fn is_done(&self, task: &Task) -> Result<bool> {
        let p = self.result(&task.id);
        match std::fs::read(&p) {
            Ok(bytes) => {
                check_result_bytes(task, &bytes).map_err(|e| {
                    anyhow::anyhow!(
                        "{} is not a result of task {} ({e}): remove it to run the task again",
                        p.display(),
                        task.id
                    )
                })?;
                Ok(true)
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(false),
            Err(e) => Err(e).with_context(|| format!("cannot read {}", p.display())),
        }
    }
}

/// Distinguishes temporary files of concurrent writers (threads and processes).
static TMP_COUNTER: AtomicUsize = AtomicUsize::new(0);

/// Writes `bytes` to `path` through a uniquely named file in `tmp` (same file system), flushed
/// to disk before the rename: the file is whole or absent, whatever kills the process.
pub fn write_atomic(tmp: &Path, path: &Path, bytes: &[u8]) -> Result<()> {
    let name = path
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let t = tmp.join(format!(
        "{name}.{}.{}.part",
        std::process::id(),
        TMP_COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&t)?;
        f.write_all(bytes)?;
        f.sync_all()
    };
    if let Err(e) = write() {
        let _ = std::fs::remove_file(&t);
        return Err(e).with_context(|| format!("cannot write {}", t.display()));
    }
    std::fs::rename(&t, path).with_context(|| format!("cannot write {}", path.display()))
}

/// The bar of a campaign run: tasks done of this run's, failed ones in its message.
const PROGRESS_TEMPLATE: &str = "[{bar:30}] {pos}/{len} done, {msg}, {elapsed} elapsed, ETA {eta}";

/// Runs the tasks of `plan_path` (the shard's, not yet done) into `dir` with `runner`.
///
/// Stops taking tasks once `stop` is set (SIGINT/SIGTERM); what is running then is the
/// runner's business ([`ProcessRunner`] kills it and records nothing). Returns the counts;
/// `interrupted` when the run stopped early.
pub fn run_plan(
    plan_path: &Path,
    dir: &Path,
    runner: &dyn TaskRunner,
    opts: &RunOptions,
    stop: &AtomicBool,
) -> Result<RunStats> {
    let (bytes, tasks) = plan::read_plan(plan_path).map_err(crate::error::BadInput)?;
    run_tasks(&bytes, &tasks, dir, runner, opts, stop)
}

/// [`run_plan`] on a parsed plan (`plan_bytes` is what `DIR/plan.jsonl` must hold).
pub fn run_tasks(
    plan_bytes: &[u8],
    tasks: &[Task],
    dir: &Path,
    runner: &dyn TaskRunner,
    opts: &RunOptions,
    stop: &AtomicBool,
) -> Result<RunStats> {
    let start = Instant::now();
    let layout = Layout {
        dir: dir.to_path_buf(),
    };
    layout.prepare(plan_bytes)?;
    let mine: Vec<&Task> = tasks
        .iter()
        .enumerate()
        .filter(|(k, _)| opts.shard.is_none_or(|s| k % s.n == s.i))
        .map(|(_, t)| t)
        .collect();
    let mut todo = Vec::with_capacity(mine.len());
    for t in &mine {
        if !layout.is_done(t)? {
            todo.push(*t);
        }
    }
    let stats = Mutex::new(RunStats {
        planned: tasks.len(),
        in_shard: mine.len(),
        already_done: mine.len() - todo.len(),
        ..RunStats::default()
    });
    // Drawn only when asked (stderr is a terminal); hidden, it writes nothing.
    let progress = crate::progress::bar(
        todo.len() as u64,
        PROGRESS_TEMPLATE,
        opts.progress && !todo.is_empty(),
    );
    progress.set_message("0 failed");
    let failed_so_far = AtomicUsize::new(0);
    let next = AtomicUsize::new(0);
    let error: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    let failed_hard = AtomicBool::new(false);
    let jobs = opts.jobs.max(1).min(todo.len().max(1));
    let worker = || loop {
        if stop.load(Ordering::SeqCst) || failed_hard.load(Ordering::SeqCst) {
            return;
        }
        let k = next.fetch_add(1, Ordering::SeqCst);
        let Some(task) = todo.get(k) else { return };
        let t0 = Instant::now();
        let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| runner.run(task)))
            .unwrap_or_else(|p| {
                let msg = p
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| p.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "unknown".into());
                Ran::Done(Box::new(TaskResult::crashed(
                    task,
                    &format!("panic: {msg}"),
                )))
            });
        let Ran::Done(result) = ran else { return };
        let wall = t0.elapsed().as_secs_f64();
        let wrote = write_atomic(
            &layout.tmp(),
            &layout.result(&task.id),
            result.to_line().as_bytes(),
        )
        .and_then(|()| {
            let timing = serde_json::json!({
                "id": task.id, "wall_time_s": wall, "executor": opts.executor,
            });
            write_atomic(
                &layout.tmp(),
                &layout.timing(&task.id),
                format!("{timing}\n").as_bytes(),
            )
        });
        if let Err(e) = wrote {
            failed_hard.store(true, Ordering::SeqCst);
            *error.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
            return;
        }
        {
            let mut s = stats.lock().unwrap_or_else(|p| p.into_inner());
            s.ran += 1;
            s.failed += usize::from(!result.reached_precut);
            s.crashed += usize::from(result.crashed);
        }
        let failed = failed_so_far.fetch_add(usize::from(!result.reached_precut), Ordering::SeqCst)
            + usize::from(!result.reached_precut);
        progress.set_message(format!("{failed} failed"));
        progress.inc(1);
    };
    std::thread::scope(|s| {
        for _ in 0..jobs {
            s.spawn(worker);
        }
    });
    progress.finish_and_clear();
    if let Some(e) = error.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(e);
    }
    let mut s = stats.into_inner().unwrap_or_else(|p| p.into_inner());
    s.remaining = s.in_shard - s.already_done - s.ran;
    s.interrupted = s.remaining > 0;
    s.wall_time_s = start.elapsed().as_secs_f64();
    Ok(s)
}

/// Whether the real simulator is in this build (`run-task` without the test-only fake).
pub const SIMULATOR_AVAILABLE: bool = true;

/// Keys of `summary.json` that depend on the machine and the clock: left out of a result so
/// that results compare byte for byte whichever executor (and host) ran them.
pub const WALL_CLOCK_KEYS: [&str; 2] = ["wall_time_s", "speed_vs_real_time"];

/// Runs `task` on the simulator exactly as `precut sim --scene S --seed N --duration D
/// --no-plots` does (same scene, configuration, runner and controller), with the task's
/// perturbation applied to the simulated world. Renders on one thread: tasks run side by side
/// and the image does not depend on the number of render threads.
///
/// Errors: the scene is not built in, or the simulator refused the run (bad input).
pub fn simulate_task(task: &Task) -> Result<TaskResult> {
    use crate::sim::scene::{Scene, BUILTIN};
    if !BUILTIN.iter().any(|(n, _)| *n == task.scene) {
        bail!(
            "task {}: scene {:?} is not a built-in scene ({})",
            task.id,
            task.scene,
            BUILTIN
                .iter()
                .map(|(n, _)| *n)
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let mut scene = Scene::load(&task.scene)?;
    scene.hardware = task.hardware;
    let cfg = crate::sim::config_for(&scene, None)?;
    let out = crate::sim::simulate(
        &scene,
        &cfg,
        crate::sim::runner::Options {
            seed: Some(task.seed),
            duration: task.duration_s,
            full_res: false,
            threads: 1,
            progress: None,
            perturbation: task.perturbation,
        },
    )
    .with_context(|| format!("task {}", task.id))?;
    let s = out.summary;
    let mut summary = serde_json::to_value(&s).context("summary")?;
    if let Some(m) = summary.as_object_mut() {
        for k in WALL_CLOCK_KEYS {
            m.remove(k);
        }
    }
    // The simulator's `reached_precut` is `precut_time_s.is_some()`, as `TaskResult::of` sets it.
    Ok(TaskResult::of(
        task,
        s.reason,
        s.precut_time_s,
        false,
        Some(summary),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::plan::{make_plan, plan_text, PerturbFile, PlanRequest, DEFAULT_PERTURB};
    use std::collections::BTreeMap;

    fn small_plan() -> Vec<Task> {
        let f = PerturbFile::parse(DEFAULT_PERTURB, "d").unwrap();
        let tasks = make_plan(
            &f,
            &PlanRequest {
                scenes: Some(vec!["open-stem".into(), "mockup-vine".into()]),
                seeds: Some(4),
                duration_s: None,
            },
        )
        .unwrap();
        // Keep it small: the nominal tasks, a few sweeps and joint samples.
        tasks.into_iter().step_by(5).take(30).collect()
    }

    fn tmpdir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!(
            "precut-campaign-{name}-{}-{}",
            std::process::id(),
            TMP_COUNTER.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn opts(jobs: usize, shard: Option<Shard>) -> RunOptions {
        RunOptions {
            jobs,
            shard,
            progress: false,
            executor: "test".into(),
        }
    }

    fn results(dir: &Path) -> BTreeMap<String, Vec<u8>> {
        let mut m = BTreeMap::new();
        for e in std::fs::read_dir(dir.join("results")).unwrap() {
            let e = e.unwrap();
            m.insert(
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            );
        }
        m
    }

    /// Counts the calls per task id, for "no task runs twice".
    struct Counting {
        calls: Mutex<BTreeMap<String, usize>>,
        /// After this many calls, set the stop flag (an interrupt mid-run).
        stop_after: Option<(usize, &'static AtomicBool)>,
    }

    impl TaskRunner for Counting {
        fn run(&self, task: &Task) -> Ran {
            let n = {
                let mut c = self.calls.lock().unwrap();
                *c.entry(task.id.clone()).or_default() += 1;
                c.values().sum::<usize>()
            };
            if let Some((k, stop)) = self.stop_after {
                if n > k {
                    stop.store(true, Ordering::SeqCst);
                    return Ran::Interrupted;
                }
            }
            Ran::Done(Box::new(fake_result(task)))
        }
    }

    #[test]
    fn jobs_and_shards_give_identical_results() {
        let tasks = small_plan();
        assert!(tasks.len() >= 24);
        let bytes = plan_text(&tasks).into_bytes();
        let stop = AtomicBool::new(false);
        let a = tmpdir("j1");
        let s1 = run_tasks(&bytes, &tasks, &a, &fake_result, &opts(1, None), &stop).unwrap();
        assert_eq!(
            (s1.ran, s1.remaining, s1.interrupted),
            (tasks.len(), 0, false)
        );
        let b = tmpdir("j2");
        run_tasks(&bytes, &tasks, &b, &fake_result, &opts(2, None), &stop).unwrap();
        let c = tmpdir("sh");
        for i in 0..2 {
            let s = run_tasks(
                &bytes,
                &tasks,
                &c,
                &fake_result,
                &opts(2, Some(Shard { i, n: 2 })),
                &stop,
            )
            .unwrap();
            assert_eq!(
                s.in_shard,
                tasks.len() / 2 + usize::from(i == 0) * (tasks.len() % 2)
            );
        }
        let ra = results(&a);
        assert_eq!(ra.len(), tasks.len());
        assert_eq!(ra, results(&b));
        assert_eq!(ra, results(&c));
        assert_eq!(std::fs::read(a.join("plan.jsonl")).unwrap(), bytes);
        // A rerun of a finished plan runs nothing.
        let again = run_tasks(&bytes, &tasks, &a, &fake_result, &opts(2, None), &stop).unwrap();
        assert_eq!((again.ran, again.already_done), (0, tasks.len()));
        for d in [a, b, c] {
            let _ = std::fs::remove_dir_all(d);
        }
    }

    #[test]
    fn interrupted_run_resumes_without_loss_or_duplicate() {
        static STOP: AtomicBool = AtomicBool::new(false);
        let tasks = small_plan();
        let bytes = plan_text(&tasks).into_bytes();
        let d = tmpdir("resume");
        let first = Counting {
            calls: Mutex::new(BTreeMap::new()),
            stop_after: Some((9, &STOP)),
        };
        let s = run_tasks(&bytes, &tasks, &d, &first, &opts(2, None), &STOP).unwrap();
        assert!(s.interrupted && s.ran >= 8 && s.ran <= 9, "{s:?}");
        assert_eq!(results(&d).len(), s.ran);
        let done_first: Vec<String> = results(&d).into_keys().collect();
        STOP.store(false, Ordering::SeqCst);
        let second = Counting {
            calls: Mutex::new(BTreeMap::new()),
            stop_after: None,
        };
        let s2 = run_tasks(&bytes, &tasks, &d, &second, &opts(2, None), &STOP).unwrap();
        assert_eq!(s2.already_done + s2.ran, tasks.len());
        assert!(!s2.interrupted);
        // No finished task ran again; every task ran to completion exactly once overall.
        let calls2 = second.calls.into_inner().unwrap();
        for id in &done_first {
            assert!(!calls2.contains_key(id.trim_end_matches(".json")));
        }
        assert!(calls2.values().all(|&c| c == 1));
        let ref_dir = tmpdir("resume-ref");
        run_tasks(
            &bytes,
            &tasks,
            &ref_dir,
            &fake_result,
            &opts(1, None),
            &STOP,
        )
        .unwrap();
        assert_eq!(results(&d), results(&ref_dir));
        for x in [d, ref_dir] {
            let _ = std::fs::remove_dir_all(x);
        }
    }

    #[test]
    fn a_panicking_task_is_recorded_as_crashed() {
        let tasks = small_plan();
        let bytes = plan_text(&tasks).into_bytes();
        let bad = tasks[3].id.clone();
        let runner = move |t: &Task| -> TaskResult {
            if t.id == bad {
                panic!("boom in {}", t.id);
            }
            fake_result(t)
        };
        let d = tmpdir("panic");
        let stop = AtomicBool::new(false);
        let s = run_tasks(&bytes, &tasks, &d, &runner, &opts(2, None), &stop).unwrap();
        assert_eq!((s.ran, s.crashed), (tasks.len(), 1));
        let r: TaskResult = serde_json::from_slice(
            &std::fs::read(d.join(format!("results/{}.json", tasks[3].id))).unwrap(),
        )
        .unwrap();
        assert!(r.crashed && !r.reached_precut);
        assert_eq!(r.reason, format!("crashed: panic: boom in {}", tasks[3].id));
        let _ = std::fs::remove_dir_all(d);
    }

    #[test]
    fn a_different_plan_or_a_foreign_result_is_refused() {
        let tasks = small_plan();
        let bytes = plan_text(&tasks).into_bytes();
        let d = tmpdir("refuse");
        let stop = AtomicBool::new(false);
        run_tasks(&bytes, &tasks, &d, &fake_result, &opts(1, None), &stop).unwrap();
        let other = plan_text(&tasks[1..]).into_bytes();
        let e =
            run_tasks(&other, &tasks[1..], &d, &fake_result, &opts(1, None), &stop).unwrap_err();
        assert!(format!("{e:#}").contains("different plan"), "{e:#}");
        std::fs::write(
            d.join(format!("results/{}.json", tasks[0].id)),
            fake_result(&tasks[1]).to_line(),
        )
        .unwrap();
        let e = run_tasks(&bytes, &tasks, &d, &fake_result, &opts(1, None), &stop).unwrap_err();
        assert!(
            format!("{e:#}").contains("is not a result of task"),
            "{e:#}"
        );
        let _ = std::fs::remove_dir_all(d);
    }

    #[test]
    fn classify_names_every_way_a_child_can_fail() {
        let t = &small_plan()[0];
        let good = fake_result(t).to_line();
        assert_eq!(classify(t, Exit::Code(0), good.as_bytes()), fake_result(t));
        let cases: [(Exit, &[u8], &str); 6] = [
            (
                Exit::Code(0),
                b"garbage\n",
                "crashed: invalid result on stdout",
            ),
            (Exit::Code(0), b"", "crashed: invalid result on stdout"),
            (
                Exit::Code(0),
                good.trim_end().as_bytes(),
                "crashed: invalid result on stdout",
            ),
            (Exit::Code(2), good.as_bytes(), "crashed: exit code 2"),
            (Exit::Signal(6), b"", "crashed: killed by signal 6"),
            (Exit::Code(101), b"", "crashed: exit code 101"),
        ];
        for (exit, out, want) in cases {
            let r = classify(t, exit, out);
            assert!(r.crashed && !r.reached_precut);
            assert_eq!(r.reason, want);
        }
        // A valid result of another task is not this task's result.
        let other = fake_result(&small_plan()[1]).to_line();
        assert!(classify(t, Exit::Code(0), other.as_bytes()).crashed);
    }

    #[test]
    fn shard_syntax() {
        assert_eq!("1/3".parse::<Shard>(), Ok(Shard { i: 1, n: 3 }));
        for bad in ["3/3", "1", "a/2", "0/0", "-1/2"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }
}
