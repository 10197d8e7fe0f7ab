//! `precut perceive --cloud FILE.ply --camera X,Y,Z --gripper X,Y,Z [--config FILE]`: one
//! camera frame through the core's perception (paper §III-A: stem model eq. (2), free space
//! and grasping target eq. (3)), printed as one JSON object.
//!
//! The cloud is in the world frame {0}; `--camera` is p_c and `--gripper` is p_g at capture
//! [m]. The output has exactly the keys of [`PerceiveJson`]: `status`, the counts `n_W n_S n_T
//! n_B n_O n_F`, the vectors `p_sb n_st n_sb plane_normal p_gd n_c` (3-arrays, `null` when not
//! defined) and the lengths `l_t l_b l` [m] (`null` when not defined). What the frame dropped
//! or refused while loading is in [`Perceived::load`] (the binary prints it on stderr).

use crate::camera::ply::{self, LoadReport};
use crate::cli::check_config;
use anyhow::{bail, Context, Result};
use precut_core::cloud::Frame;
use precut_core::config::Config;
use precut_core::perception::{perceive, Percept, PerceptionScratch};
use precut_core::Vec3;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The default configuration, relative to the working directory.
pub const DEFAULT_CONFIG: &str = "fixtures/config/paper.json";

// The paper's configuration compiled in: the default when no file is found.
use crate::paper::CONFIG as PAPER_CONFIG;

/// Stack for the worker thread: [`Frame`] is ≈ 1.1 MB and the perception scratch holds
/// per-frame buffers too; building them (even to box them) may go through the stack in
/// debug builds, so the work runs on a thread whose stack holds both with room to spare.
const WORKER_STACK: usize = 64 << 20;

/// Largest cloud file read [bytes]. A full frame (45,440 points) with generous extra vertex
/// properties is a few MB; this bounds memory against a wrong or hostile file.
pub const MAX_CLOUD_BYTES: u64 = 256 << 20;

/// Reads a whole file, refusing one larger than `max` bytes before reading it.
fn read_bounded(path: &Path, max: u64) -> Result<Vec<u8>> {
    use std::io::Read;
    let file = std::fs::File::open(path)?;
    let mut bytes = Vec::new();
    // `take(max + 1)` bounds the read even if the file grows meanwhile.
    file.take(max.saturating_add(1)).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > max {
        bail!("file larger than {max} bytes");
    }
    Ok(bytes)
}

/// The arguments of `precut perceive`.
#[derive(Clone, Debug, PartialEq, clap::Args)]
pub struct Args {
    /// The cloud in the world frame [m]: PLY (ascii or binary) with x y z and a `label`
    /// (1 = stem) or `red green blue` vertex property.
    #[arg(long, value_name = "FILE.ply")]
    pub cloud: PathBuf,
    /// Camera position p_c at capture, X,Y,Z [m].
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true, value_parser = parse_vec3)]
    pub camera: [f64; 3],
    /// Gripper position p_g at capture, X,Y,Z [m].
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true, value_parser = parse_vec3)]
    pub gripper: [f64; 3],
    /// Configuration (default: fixtures/config/paper.json in the working directory, else the
    /// source tree's, else the copy compiled in).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// `precut perceive` for `main`: the JSON object, or the whole error chain as one message.
/// What loading the cloud dropped or refused goes to stderr (stdout stays one object).
pub fn run_cli(args: &Args) -> std::result::Result<serde_json::Value, String> {
    let out = run(args).map_err(|e| format!("{e:#}"))?;
    eprintln!("precut perceive: {}: {}", args.cloud.display(), out.load);
    serde_json::to_value(&out.json).map_err(|e| format!("cannot encode the result: {e}"))
}

/// The printed object: exactly these keys, in this order.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[allow(non_snake_case)]
pub struct PerceiveJson {
    pub status: String,
    pub n_W: u64,
    pub n_S: u64,
    pub n_T: u64,
    pub n_B: u64,
    pub n_O: u64,
    pub n_F: u64,
    pub p_sb: Option<[f64; 3]>,
    pub n_st: Option<[f64; 3]>,
    pub n_sb: Option<[f64; 3]>,
    pub plane_normal: Option<[f64; 3]>,
    pub p_gd: Option<[f64; 3]>,
    pub n_c: Option<[f64; 3]>,
    pub l_t: Option<f64>,
    pub l_b: Option<f64>,
    pub l: Option<f64>,
}

/// The result of [`run`]: the JSON object and what loading the cloud dropped or refused.
#[derive(Clone, Debug, PartialEq)]
pub struct Perceived {
    pub json: PerceiveJson,
    pub load: LoadReport,
}

/// Parses `X,Y,Z` (three finite numbers) [m].
pub fn parse_vec3(s: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [x, y, z] = parts[..] else {
        return Err(format!(
            "expected X,Y,Z (three comma-separated numbers), got `{s}`"
        ));
    };
    let mut out = [0.0; 3];
    for (o, (t, axis)) in out.iter_mut().zip([(x, "X"), (y, "Y"), (z, "Z")]) {
        let v: f64 = t
            .parse()
            .map_err(|_| format!("{axis} = `{t}` is not a number (in `{s}`)"))?;
        if !v.is_finite() {
            return Err(format!("{axis} = `{t}` must be finite (in `{s}`)"));
        }
        *o = v;
    }
    Ok(out)
}

/// `fixtures/config/paper.json` in the working directory if it is there, else the one of the
/// source tree this binary was built from.
pub fn default_config_path() -> Option<PathBuf> {
    let cwd = Path::new(DEFAULT_CONFIG);
    if cwd.is_file() {
        return Some(cwd.to_path_buf());
    }
    let built = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(DEFAULT_CONFIG);
    built.is_file().then_some(built)
}

/// Runs `precut perceive`: reads the config and the cloud, fills one boxed [`Frame`], runs
/// [`perceive`] once. Every failure is an error naming the file and what is wrong (line or
/// byte offset for the cloud, field and rule for the config); nothing is printed here.
pub fn run(args: &Args) -> Result<Perceived> {
    let cfg = match args.config.clone().or_else(default_config_path) {
        Some(path) => check_config::load(&path)?,
        None => Config::from_json(PAPER_CONFIG.as_bytes())
            .map_err(|e| anyhow::anyhow!("compiled-in {DEFAULT_CONFIG}: {e}"))?,
    };
    let bytes = read_bounded(&args.cloud, MAX_CLOUD_BYTES)
        .with_context(|| format!("cannot read cloud {}", args.cloud.display()))?;
    let cloud = ply::parse(&bytes).with_context(|| format!("cloud {}", args.cloud.display()))?;
    let (camera, gripper) = (args.camera, args.gripper);
    let worker = std::thread::Builder::new()
        .name("perceive".into())
        .stack_size(WORKER_STACK)
        .spawn(move || perceive_cloud(&cloud, camera, gripper, &cfg))
        .context("cannot start the perception thread")?;
    match worker.join() {
        Ok(r) => r,
        Err(_) => bail!("the perception thread panicked (a bug: please report it)"),
    }
}

/// One frame from `cloud` through the core. Needs a large stack (see [`WORKER_STACK`]).
fn perceive_cloud(
    cloud: &ply::PlyCloud,
    camera: [f64; 3],
    gripper: [f64; 3],
    cfg: &Config,
) -> Result<Perceived> {
    let mut frame = Box::new(Frame::new());
    let p_c = Vec3::from(camera);
    let p_g = Vec3::from(gripper);
    frame
        .begin(0.0, p_c, p_g, cfg.perception.stem_range)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let load = ply::fill_frame(cloud, &mut frame);
    let mut scratch = Box::new(PerceptionScratch::new());
    let percept = perceive(&frame, &cfg.perception, &mut scratch);
    let json = to_json(&percept)?;
    Ok(Perceived { json, load })
}

fn v3(v: &Vec3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// The printed object of a [`Percept`]. A non-finite number would be a core bug (the core
/// promises finite outputs); it is an error here rather than a silent `null`.
pub fn to_json(p: &Percept) -> Result<PerceiveJson> {
    let stem = p.stem.as_ref();
    let free = p.free.as_ref();
    let json = PerceiveJson {
        status: p.status.as_str().to_string(),
        n_W: p.n_w as u64,
        n_S: p.n_s as u64,
        n_T: p.n_t as u64,
        n_B: p.n_b as u64,
        n_O: p.n_o as u64,
        n_F: p.n_f as u64,
        p_sb: stem.map(|s| v3(&s.p_sb)),
        n_st: stem.map(|s| v3(&s.n_st)),
        n_sb: stem.map(|s| v3(&s.n_sb)),
        plane_normal: free.and_then(|f| f.plane_normal.as_ref().map(v3)),
        p_gd: free.and_then(|f| f.p_gd.as_ref().map(v3)),
        n_c: free.and_then(|f| f.n_c.as_ref().map(v3)),
        l_t: stem.map(|s| s.l_t),
        l_b: stem.map(|s| s.l_b),
        l: stem.map(|s| s.l),
    };
    let finite = [
        json.p_sb,
        json.n_st,
        json.n_sb,
        json.plane_normal,
        json.p_gd,
        json.n_c,
    ]
    .iter()
    .flatten()
    .flatten()
    .chain([json.l_t, json.l_b, json.l].iter().flatten())
    .all(|v| v.is_finite());
    if !finite {
        bail!("perception returned a non-finite value (a core bug): {json:?}");
    }
    Ok(json)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn oversized_files_are_refused_before_reading() {
        let p = std::env::temp_dir().join(format!("precut-bounded-{}", std::process::id()));
        std::fs::write(&p, [7u8; 100]).unwrap();
        assert_eq!(read_bounded(&p, 100).unwrap().len(), 100);
        let e = read_bounded(&p, 99).unwrap_err();
        assert_eq!(e.to_string(), "file larger than 99 bytes");
        std::fs::remove_file(&p).unwrap();
    }

    #[test]
    fn vec3_arguments_are_checked() {
        assert_eq!(parse_vec3("1,-2.5, 3e-1"), Ok([1.0, -2.5, 0.3]));
        assert!(parse_vec3("1,2").unwrap_err().contains("X,Y,Z"));
        assert!(parse_vec3("1,2,3,4").unwrap_err().contains("X,Y,Z"));
        assert!(parse_vec3("1,x,3").unwrap_err().contains("Y = `x`"));
        assert!(parse_vec3("1,2,inf").unwrap_err().contains("finite"));
        assert!(parse_vec3("").is_err());
    }
}
