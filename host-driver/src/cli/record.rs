//! `precut record --scene NAME|FILE --out FILE [--seed N] [--duration S] [--config FILE]
//! [--level L] [--format 1|2|3] [--hardware ideal|ur5e-d415] [--inject FAULT --inject-at S]` (the same as `precut sim --record FILE` without the figures): a simulated run with the core controller, every core call (inputs and
//! outputs) written to a golden trace (format: [`crate::golden`]). Prints a JSON summary;
//! exit 0 when the trace is written (whatever the run's outcome), 2 on bad input or a failure
//! (nothing written then).

use std::path::PathBuf;

use anyhow::{bail, Result};
use serde_json::{json, Value};

use crate::golden::{self, Compression, NoProbe, RecordOptions};

/// Arguments of `precut record`.
#[derive(Clone, Debug, clap::Args)]
pub struct Args {
    /// Built-in scene name (as `precut sim`) or a scene file (JSON).
    #[arg(long, value_name = "NAME|FILE", default_value = "mockup-vine")]
    pub scene: String,
    /// The trace to write.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Seed of every random model (default: the scene's).
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Simulated duration [s] (default: the scene's).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Controller configuration (default: fixtures/config/paper.json; arms from the scene).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// zlib level of the body, 0 (none: uncompressed body) to 9.
    #[arg(long, value_name = "L", default_value_t = 9)]
    pub level: u32,
    /// Provoke a core fault by changing what the core is handed (recorded as handed):
    /// non-finite, time-backwards, frame-timeout, force-limit, joint-margin, clearance.
    #[arg(long, value_name = "FAULT")]
    pub inject: Option<String>,
    /// Format version to write: 3 (chunked body, frames stored as their depth image where it
    /// rebuilds them bit for bit), 2 (chunked, frames as points) or 1 (one zlib stream; to
    /// compare sizes).
    #[arg(long, value_name = "V", default_value_t = 3)]
    pub format: u32,
    /// Sensor hardware profile, as `precut sim --hardware`: ideal or ur5e-d415 (its depth
    /// image has holes and flying pixels; they are part of the image a compact frame stores).
    #[arg(long, value_name = "PROFILE")]
    pub hardware: Option<String>,
    /// Simulated time from which --inject acts [s].
    #[arg(long, value_name = "S", default_value_t = 0.1, requires = "inject")]
    pub inject_at: f64,
}

/// The whole subcommand: the JSON summary and the line for stderr ([`told`]), or the error
/// (exit 2).
pub fn run(args: &Args) -> Result<(Value, String)> {
    let (scene, cfg) = super::sim::scene_and_config(
        &args.scene,
        args.hardware.as_deref(),
        args.config.as_deref(),
        args.duration,
    )?;
    if !(1..=3).contains(&args.format) {
        bail!("--format must be 1, 2 or 3, got {}", args.format);
    }
    if args.level > 9 {
        bail!("--level must be 0..=9, got {}", args.level);
    }
    let opts = RecordOptions {
        seed: args.seed,
        duration: args.duration,
        compression: match (args.level, args.format) {
            (0, _) => Compression::None,
            (l, 1) => Compression::Zlib(l),
            (l, _) => Compression::Chunked(l),
        },
        version: args.format,
        threads: 2,
        full_res: false,
        inject: match &args.inject {
            None => None,
            Some(name) => {
                let Some(i) = golden::Inject::from_name(name) else {
                    bail!(
                        "--inject {name:?}: expected one of {}",
                        golden::Inject::ALL.map(|i| i.as_str()).join(", ")
                    );
                };
                if !(args.inject_at.is_finite() && args.inject_at >= 0.0) {
                    bail!("--inject-at must be a time >= 0 s, got {}", args.inject_at);
                }
                if i == golden::Inject::JointMargin && args.inject_at != 0.0 {
                    bail!(
                        "--inject joint-margin acts from the first cycle (--inject-at 0), got --inject-at {}: a reading that jumps to the limit mid-run is an implausible measurement, not a joint limit",
                        args.inject_at
                    );
                }
                Some((i, args.inject_at))
            }
        },
    };
    let bar = crate::progress::sim_bar("precut record");
    let progress = bar.as_ref().map(crate::progress::share_callback);
    let r = golden::record_with_progress(&scene, &cfg, &args.out, opts, &mut NoProbe, progress);
    if let Some(pb) = &bar {
        pb.finish_and_clear();
    }
    let r = r?;
    let line = told(&r);
    let v = json!({
        "out": r.path.display().to_string(),
        "scene": r.summary.scene,
        "seed": r.summary.seed,
        "frames": r.frames,
        "cycles": r.cycles,
        "stem_frames": r.stem_frames,
        "compact_frames": r.compact_frames,
        "bytes": r.bytes,
        "final_phase": r.summary.final_phase,
        "bimanual_start_s": r.summary.bimanual_start_s,
        "reached_precut": r.summary.reached_precut,
        "reason": r.summary.reason,
        "inject": args.inject,
    });
    Ok((v, line))
}

/// The line `precut record` prints on stderr: where the trace is, what it holds and how the
/// run went, e.g. `trace written: out/mockup.trace (1727 frames, 29745 cycles, 10491230
/// bytes); pre-cut reached at 28.97 s (bimanual from 10.44 s)`.
pub fn told(r: &golden::Recorded) -> String {
    format!(
        "trace written: {} ({} frames, {} cycles, {} bytes); {}",
        r.path.display(),
        r.frames,
        r.cycles,
        r.bytes,
        super::sim::outcome(&r.summary)
    )
}
