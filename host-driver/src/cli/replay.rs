//! `precut replay FILE (--camera-pose POSE | --joints Q1,…,Q6 | --joints-file FILE)
//! [--gripper X,Y,Z | --gripper-joints Q1,…,Q6] [--config FILE] [--magnitude 3]
//! [--controller]`: the §III-A perception of the core on every depth frame of a RealSense
//! recording.
//!
//! Output: JSON Lines on stdout, one object per depth frame in playback order, with the keys
//! `frame` (0-based index), `t_capture` [s] and then exactly the keys of `precut perceive`
//! ([`super::perceive::PerceiveJson`], built by the same [`super::perceive::to_json`]); with `--controller` one more key, `ingest`:
//! `{"report": "accepted"|"stale"|"ignored", "pair_index": {"status", "pairs", "candidates",
//! "pivots", "obstacles"}}` — what `Controller::ingest_frame` did with the frame and the
//! unveiling pair index it left. All lines are printed after the whole recording replayed:
//! on any error stdout stays empty (exit code 2, the message on stderr). A summary (frames,
//! points offered, dropped and refused by reason, warnings) goes to stderr.
//!
//! The camera pose at capture: `--camera-pose` (T_wc as for `precut camera decimate`),
//! `--joints` (the camera arm's joints, constant: T_wc = FK ∘ hand–eye of the
//! configuration's `arms.camera`), or `--joints-file` (a time series interpolated at each
//! capture time; formats in [`crate::camera::joints`]). p_g: `--gripper`, or the grasping
//! arm's tool position at `--gripper-joints` (default: all zero) from `arms.grasp`.

use crate::camera::joints::{parse_joints, JointSeries, PoseSource};
use crate::camera::replay::{replay, GripperSource, Replay, ReplayFrame, ReplayOptions};
use crate::camera::world::CameraPose;
use crate::cli::perceive::{self, PerceiveJson};
use anyhow::{Context, Result};
use precut_core::config::Config;
use serde::Serialize;
use std::path::PathBuf;

// The paper's configuration compiled in: the default when no file is found (as `precut
// perceive`).
use crate::paper::CONFIG as PAPER_CONFIG;

/// The arguments of `precut replay`.
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("pose").required(true).args(["camera_pose", "joints", "joints_file"])))]
pub struct ReplayArgs {
    /// The recording (.bag, .db3 or .mcap).
    pub file: PathBuf,
    /// Camera pose T_wc at capture, "x,y,z,qx,qy,qz,qw" [m] or 16 row-major values of a 4x4
    /// matrix, the same for every frame.
    #[arg(long, allow_hyphen_values = true, value_parser = parse_pose)]
    pub camera_pose: Option<CameraPose>,
    /// The camera arm's joints Q1,…,Q6 [rad], the same for every frame: T_wc is the forward
    /// kinematics with the configuration's base and hand–eye (`arms.camera`).
    #[arg(long, value_name = "Q1,..,Q6", allow_hyphen_values = true, value_parser = parse_joints_arg)]
    pub joints: Option<[f64; 6]>,
    /// A time series of the camera arm's joints on the recording's clock, interpolated
    /// linearly at each capture time: CSV lines `t,q1,…,q6` or JSON (`.json`) `[{"t": s,
    /// "q": [6 values]}]`.
    #[arg(long, value_name = "FILE")]
    pub joints_file: Option<PathBuf>,
    /// Gripper position p_g at capture, X,Y,Z [m].
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true, value_parser = perceive::parse_vec3,
          conflicts_with = "gripper_joints")]
    pub gripper: Option<[f64; 3]>,
    /// p_g as the grasping arm's tool position at these joints [rad] (`arms.grasp`); the
    /// default when neither this nor --gripper is given is all zero.
    #[arg(long, value_name = "Q1,..,Q6", allow_hyphen_values = true, value_parser = parse_joints_arg)]
    pub gripper_joints: Option<[f64; 6]>,
    /// Configuration (default: fixtures/config/paper.json in the working directory, else the
    /// source tree's, else the copy compiled in — as `precut perceive`).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Decimation magnitude, 1–8 (librealsense's filter_magnitude).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u8).range(1..=8))]
    pub magnitude: u8,
    #[command(flatten)]
    pub red: super::camera::RedArgs,
    /// Also feed every frame to a Controller and print what ingest_frame did (key `ingest`).
    #[arg(long)]
    pub controller: bool,
    #[command(flatten)]
    pub topics: crate::cli::camera::TopicArgs,
}

fn parse_pose(s: &str) -> Result<CameraPose, String> {
    CameraPose::parse(s)
}

fn parse_joints_arg(s: &str) -> Result<[f64; 6], String> {
    parse_joints(s).map_err(|e| e.to_string())
}

#[derive(Serialize)]
struct PairIndexJson {
    status: &'static str,
    pairs: usize,
    candidates: u64,
    pivots: usize,
    obstacles: usize,
}

#[derive(Serialize)]
struct IngestJson {
    report: &'static str,
    pair_index: PairIndexJson,
}

/// One printed line.
#[derive(Serialize)]
struct Line {
    frame: u64,
    t_capture: f64,
    #[serde(flatten)]
    percept: PerceiveJson,
    #[serde(skip_serializing_if = "Option::is_none")]
    ingest: Option<IngestJson>,
}

fn line(f: &ReplayFrame) -> Result<String> {
    let l = Line {
        frame: f.index,
        t_capture: f.t_capture,
        percept: perceive::to_json(&f.percept)?,
        ingest: f.ingest.map(|i| IngestJson {
            report: i.report,
            pair_index: PairIndexJson {
                status: i.pair_status,
                pairs: i.pairs,
                candidates: i.candidates,
                pivots: i.pivots,
                obstacles: i.obstacles,
            },
        }),
    };
    Ok(serde_json::to_string(&l)?)
}

/// The whole stdout of a replay: one line per frame.
pub fn json_lines(r: &Replay) -> Result<String> {
    let mut out = String::new();
    for f in &r.frames {
        out.push_str(&line(f)?);
        out.push('\n');
    }
    Ok(out)
}

/// The stderr summary of a replay.
pub fn summary(file: &std::path::Path, r: &Replay) -> String {
    let n = r.frames.len();
    let offered: usize = r.frames.iter().map(|f| f.offered).sum();
    let sum =
        |g: fn(&ReplayFrame) -> u32| -> u64 { r.frames.iter().map(|f| u64::from(g(f))).sum() };
    let non_finite = sum(|f| f.dropped.non_finite);
    let far = sum(|f| f.dropped.stem_out_of_range);
    let frame_full = sum(|f| f.dropped.frame_full);
    let stem_full = sum(|f| f.dropped.stem_full);
    let mut s = format!(
        "precut replay: {}: {n} frames, {offered} points offered, p_g = {:?}; dropped: {non_finite} non-finite, {far} stem beyond stem_range; refused: {frame_full} frame full, {stem_full} stem full",
        file.display(),
        r.p_g
    );
    for w in &r.warnings {
        s.push_str("\nwarning: ");
        s.push_str(w);
    }
    s
}

/// Runs `precut replay`: every error is about the input (exit code 2).
pub fn run(a: ReplayArgs) -> Result<()> {
    let cfg = match a.config.clone().or_else(perceive::default_config_path) {
        Some(path) => super::check_config::load(&path)?,
        None => Config::from_json(PAPER_CONFIG.as_bytes())
            .map_err(|e| anyhow::anyhow!("compiled-in {}: {e}", perceive::DEFAULT_CONFIG))?,
    };
    let red = a.red.threshold()?;
    let pose = match (a.camera_pose, a.joints, &a.joints_file) {
        (Some(p), None, None) => PoseSource::Fixed(p),
        (None, Some(q), None) => PoseSource::joints(&cfg.arms.camera, q),
        (None, None, Some(path)) => {
            PoseSource::series(&cfg.arms.camera, JointSeries::read(path)?)
        }
        _ => anyhow::bail!(
            "give exactly one of --camera-pose, --joints, --joints-file (the camera pose at capture)"
        ),
    };
    let gripper = match (a.gripper, a.gripper_joints) {
        (Some(p), _) => GripperSource::Position(p),
        (None, Some(q)) => GripperSource::Joints(q),
        (None, None) => GripperSource::Joints([0.0; 6]),
    };
    let opt = ReplayOptions {
        magnitude: a.magnitude,
        red,
        pose,
        gripper,
        controller: a.controller,
        topics: a.topics.choice(),
    };
    let r =
        replay(&a.file, &cfg, &opt).with_context(|| format!("replaying {}", a.file.display()))?;
    let text = json_lines(&r)?;
    eprintln!("{}", summary(&a.file, &r));
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => Ok(r?),
    }
}
