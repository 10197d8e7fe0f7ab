//! `precut sim [--scene NAME|FILE] [--out DIR] [--seed N] [--duration S] [--no-plots]
//! [--full-res] [--config FILE] [--hardware ideal|ur5e-d415] [--record FILE] [--mcap FILE]`: the
//! whole task on a simulated copy of the paper's lab set-up.
//!
//! Writes `trace.csv`, `summary.json` and the figures into `--out` (default
//! `out/sim-<scene>/`) and prints the summary on stdout. Exit code 0 when the pre-cut state is
//! reached, 1 when not (the summary says why), 2 on bad input (nothing written then).

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use precut_core::config::Config;

use crate::report::{figures, summary::Summary, trace};
use crate::sim::core_brain::CoreBrain;
use crate::sim::runner::{self, Options, Outcome};
use crate::sim::scene::Scene;

/// The paper's configuration: the controller's default parameters.
pub const PAPER_CONFIG: &str = include_str!("../../../fixtures/config/paper.json");

/// Arguments of `precut sim`.
#[derive(Clone, Debug, clap::Args)]
pub struct Args {
    /// Built-in scene name (mockup-vine, open-stem, leaf-occluded, wire-near-stem,
    /// dense-canopy, windy-canopy, stem-hidden-start, fragile-stem, arms-close) or a scene file
    /// (JSON).
    #[arg(long, value_name = "NAME|FILE", default_value = "mockup-vine")]
    pub scene: String,
    /// Output folder (default: out/sim-<scene>/).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Seed of every random model (default: the scene's).
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Simulated duration [s] (default: the scene's).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Do not draw the figures.
    #[arg(long)]
    pub no_plots: bool,
    /// Render 848×480 and decimate with librealsense's median rule (slower).
    #[arg(long)]
    pub full_res: bool,
    /// Controller configuration (JSON as fixtures/config/paper.json; its `arms` are replaced
    /// by the scene's).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Sensor hardware profile: ideal (the scene file's models) or ur5e-d415 (the real
    /// cell's figures, docs/hardware.md). Default: the scene's `hardware` field.
    #[arg(long, value_name = "PROFILE")]
    pub hardware: Option<String>,
    /// Also write every core call (inputs and outputs) to this golden trace
    /// (`precut verify FILE` replays it; `precut record` does only this).
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Also write the run as one MCAP file for Foxglove (point clouds, both arms' frames, the
    /// controller's points, per-cycle telemetry; see docs/mcap.md).
    #[arg(long, value_name = "FILE", conflicts_with = "record")]
    pub mcap: Option<PathBuf>,
}

/// Bad input (exit 2) or a failure while running or writing (also exit 2: no result).
#[derive(Debug)]
pub struct BadInput(pub anyhow::Error);

/// `main`'s arm: prints the summary (exit 0 reached, 1 not) or the error (exit 2).
pub fn main(args: &Args) -> std::process::ExitCode {
    use std::io::Write;
    match run(args) {
        Ok(summary) => {
            let text = summary.to_json();
            if let Err(e) = std::io::stdout().lock().write_all(text.as_bytes()) {
                eprintln!("error: cannot write the summary: {e}");
                return std::process::ExitCode::from(2);
            }
            if summary.reached_precut {
                std::process::ExitCode::SUCCESS
            } else {
                eprintln!("pre-cut state not reached: {}", summary.reason);
                std::process::ExitCode::from(1)
            }
        }
        Err(BadInput(e)) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

/// The controller configuration for `scene`: `--config` or the paper's, with the scene's arms.
pub fn config_for(scene: &Scene, path: Option<&Path>) -> Result<Config> {
    let text = match path {
        Some(p) => {
            std::fs::read(p).with_context(|| format!("cannot read config {}", p.display()))?
        }
        None => PAPER_CONFIG.as_bytes().to_vec(),
    };
    let mut cfg = Config::from_json(&text).map_err(|e| anyhow::anyhow!("config: {e}"))?;
    cfg.arms = scene.arms;
    cfg.validate()
        .map_err(|e| anyhow::anyhow!("config with the scene's arms: {e}"))?;
    Ok(cfg)
}

/// Runs one scene with the core controller. `progress`: draw a bar on stderr.
///
/// Runs on its own thread with a large stack: the core's `Controller` holds its buffers inline
/// (a few MB) and is built by value before it is boxed.
pub fn simulate(scene: &Scene, cfg: &Config, opts: Options) -> Result<Outcome> {
    std::thread::scope(|s| {
        let h = std::thread::Builder::new()
            .name("precut-sim".into())
            .stack_size(SIM_STACK)
            .spawn_scoped(s, move || {
                let mut brain = CoreBrain::new(cfg, &scene.p_r0)?;
                runner::run(
                    scene,
                    cfg.joint_space.dt,
                    cfg.camera_arm.r,
                    cfg.grasp_arm.f_d,
                    &mut brain,
                    opts,
                )
            })
            .context("cannot start the simulation thread")?;
        h.join()
            .map_err(|_| anyhow::anyhow!("the simulation thread panicked"))?
    })
}

/// [`simulate`] with the run also written to `sink` (`--mcap`); returns the outcome and the
/// number of frames the controller ingested (the clouds written).
pub fn simulate_mcap(
    scene: &Scene,
    cfg: &Config,
    opts: Options,
    sink: &crate::foxglove::McapSink,
) -> Result<(Outcome, u64)> {
    std::thread::scope(|s| {
        let h = std::thread::Builder::new()
            .name("precut-sim".into())
            .stack_size(SIM_STACK)
            .spawn_scoped(s, move || {
                let core = CoreBrain::new(cfg, &scene.p_r0)?;
                let mut brain = crate::foxglove::sim::McapBrain::new(core, sink);
                let out = runner::run(
                    scene,
                    cfg.joint_space.dt,
                    cfg.camera_arm.r,
                    cfg.grasp_arm.f_d,
                    &mut brain,
                    opts,
                )?;
                Ok((out, brain.frames))
            })
            .context("cannot start the simulation thread")?;
        h.join()
            .map_err(|_| anyhow::anyhow!("the simulation thread panicked"))?
    })
}

/// Stack of the simulation thread [bytes]: room for the controller built by value.
const SIM_STACK: usize = 256 << 20;

/// Writes trace.csv, summary.json and (unless `plots` is false) the figures into `dir`.
pub fn write_outputs(dir: &Path, out: &Outcome, cfg: &Config, plots: bool) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut csv = Vec::with_capacity(out.rows.len() * 160);
    trace::write(&mut csv, &out.rows).context("trace.csv")?;
    write_atomic(&dir.join("trace.csv"), &csv)?;
    write_atomic(&dir.join("summary.json"), out.summary.to_json().as_bytes())?;
    if plots {
        figures::write_all(
            dir,
            &out.rows,
            cfg.camera_arm.r,
            cfg.grasp_arm.f_d,
            out.summary.bimanual_start_s,
            &out.views,
            &out.free_view,
        )?;
    }
    Ok(())
}

/// Writes `path` through a temporary file and a rename, so that no half-written file stays.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

fn progress_bar() -> Option<Box<dyn FnMut(f64) + Send>> {
    if !std::io::stderr().is_terminal() {
        return None;
    }
    Some(Box::new(|x: f64| {
        let n = (x * 40.0).round() as usize;
        eprint!(
            "\r[{}{}] {:3.0}%",
            "#".repeat(n),
            " ".repeat(40 - n.min(40)),
            x * 100.0
        );
        if x >= 1.0 {
            eprintln!();
        }
    }))
}

/// The whole subcommand: Ok(summary) when the run happened (reached or not), Err on bad input.
pub fn run(args: &Args) -> Result<Summary, BadInput> {
    let go = || -> Result<(Scene, Config, PathBuf)> {
        let mut scene = Scene::load(&args.scene)?;
        if let Some(h) = &args.hardware {
            scene.hardware = crate::sim::scene::Hardware::parse(h)?;
        }
        let cfg = config_for(&scene, args.config.as_deref())?;
        if let Some(d) = args.duration {
            if !(d.is_finite() && d > 0.0 && d <= 3600.0) {
                bail!("--duration must be in (0, 3600] s, got {d}");
            }
        }
        let dir = args
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from(format!("out/sim-{}", scene.name)));
        Ok((scene, cfg, dir))
    };
    let (scene, cfg, dir) = go().map_err(BadInput)?;
    let opts = Options {
        seed: args.seed,
        duration: args.duration,
        full_res: args.full_res,
        threads: 2,
        progress: progress_bar(),
        perturbation: crate::campaign::Perturbation::NOMINAL,
    };
    let mut mcap_stats = None;
    let out = match (&args.record, &args.mcap) {
        (None, None) => simulate(&scene, &cfg, opts).map_err(BadInput)?,
        (Some(path), _) => {
            let ropts = crate::golden::RecordOptions {
                seed: args.seed,
                duration: args.duration,
                full_res: args.full_res,
                ..Default::default()
            };
            let r = crate::golden::record(&scene, &cfg, path, ropts, &mut crate::golden::NoProbe)
                .map_err(BadInput)?;
            eprintln!(
                "precut sim: recorded {} frames, {} cycles ({} bytes) to {}",
                r.frames,
                r.cycles,
                r.bytes,
                r.path.display()
            );
            r.outcome
        }
        (None, Some(path)) => {
            let geo = crate::foxglove::Geometry::of(&cfg);
            let sink = crate::foxglove::McapSink::create(path, geo).map_err(BadInput)?;
            let (out, ingested) = simulate_mcap(&scene, &cfg, opts, &sink).map_err(BadInput)?;
            let s = &out.summary;
            sink.metadata(
                "precut.run",
                [
                    ("scene", s.scene.clone()),
                    ("seed", s.seed.to_string()),
                    ("frames_captured", s.frames.to_string()),
                    ("frames_ingested", ingested.to_string()),
                    ("cycles", s.cycles.to_string()),
                ]
                .into_iter()
                .map(|(k, v)| (k.to_string(), v))
                .collect(),
            );
            let stats = sink.finish().map_err(BadInput)?;
            eprintln!(
                "mcap: {} ({} bytes; {} clouds, {} transforms, {} scene updates, {} telemetry; writer busy {:.3} s)",
                path.display(),
                stats.bytes,
                stats.clouds,
                stats.transforms,
                stats.scenes,
                stats.telemetry,
                stats.busy_s
            );
            mcap_stats = Some(stats);
            out
        }
    };
    if std::io::stderr().is_terminal() {
        eprintln!();
    }
    write_outputs(&dir, &out, &cfg, !args.no_plots).map_err(BadInput)?;
    if let Some(stats) = mcap_stats {
        // What the writer did, beside summary.json: the figures of docs/mcap.md come from here.
        let v = serde_json::json!({
            "file": args.mcap.as_ref().map(|p| p.display().to_string()),
            "bytes": stats.bytes,
            "clouds": stats.clouds,
            "transforms": stats.transforms,
            "scene_updates": stats.scenes,
            "telemetry": stats.telemetry,
            "writer_busy_s": stats.busy_s,
            "write_mb_per_s": stats.bytes as f64 / 1e6 / stats.busy_s.max(1e-9),
            "sim_wall_time_s": out.summary.wall_time_s,
        });
        let text = serde_json::to_string_pretty(&v).map_err(|e| BadInput(e.into()))? + "\n";
        write_atomic(&dir.join("mcap.json"), text.as_bytes()).map_err(BadInput)?;
    }
    Ok(out.summary)
}
