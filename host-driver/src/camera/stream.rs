//! `precut camera stream realsense[:SERIAL] [--playback FILE] --frames N --out DIR`: framesets
//! from the live bridge ([`super::bridge`]) written as `precut camera decimate` writes a
//! recording's frames (`depth_NNNNNN.f32|ply`, `intrinsics.json`), plus `stream.json`.
//!
//! Like `decimate`, nothing is half-written: the files go to a staging directory inside `DIR`
//! and are moved into place only when the stream ended well.

use super::bridge::{to_cloud, Bridge, BridgeError, BridgeOptions, ClockMap, Next};
use super::deproject::vertices_le_bytes;
use super::export::{intrinsics_json, remove_stale_outputs, OutFormat};
use super::label::RedThreshold;
use super::ply::to_ply;
use super::CameraError;
use crate::rtsetup::MonoNs;
use serde_json::{json, Value};
use std::path::Path;
use std::time::Duration;

/// How long to wait for the first frameset (a recording's playback starts after its index is
/// read) and for every later one before the camera counts as stalled.
pub const FIRST_FRAME_TIMEOUT: Duration = Duration::from_secs(20);
pub const STALL_TIMEOUT: Duration = Duration::from_secs(3);

/// What `stream_to_dir` does.
#[derive(Debug, Clone)]
pub struct StreamOptions {
    pub bridge: BridgeOptions,
    /// Stop after this many framesets (a recording may end before).
    pub frames: u64,
    pub magnitude: u8,
    pub format: OutFormat,
    pub red: RedThreshold,
}

/// Why a stream failed.
#[derive(Debug, thiserror::Error)]
pub enum StreamError {
    #[error(transparent)]
    Bridge(#[from] BridgeError),
    #[error(transparent)]
    Camera(#[from] CameraError),
}

/// Nearest-rank percentiles p50, p99 and the maximum of `xs` (0 when empty).
pub fn percentiles(xs: &[f64]) -> Value {
    let mut s = xs.to_vec();
    s.sort_by(f64::total_cmp);
    let q = |q: f64| {
        if s.is_empty() {
            return 0.0;
        }
        let rank = ((q * s.len() as f64).ceil() as usize).clamp(1, s.len());
        s[rank - 1]
    };
    json!({"p50": q(0.5), "p99": q(0.99), "max": q(1.0)})
}

/// Streams into `out_dir`; returns the `stream.json` it wrote.
pub fn stream_to_dir(out_dir: &Path, opt: &StreamOptions) -> Result<Value, StreamError> {
    std::fs::create_dir_all(out_dir).map_err(|e| CameraError::io(out_dir, e))?;
    let staging = out_dir.join(format!(".precut-staging-{}", std::process::id()));
    if staging.exists() {
        std::fs::remove_dir_all(&staging).map_err(|e| CameraError::io(&staging, e))?;
    }
    std::fs::create_dir(&staging).map_err(|e| CameraError::io(&staging, e))?;
    let r = write_stream(&staging, opt).and_then(|(names, v)| {
        remove_stale_outputs(out_dir, &names)?;
        for name in &names {
            let to = out_dir.join(name);
            std::fs::rename(staging.join(name), &to).map_err(|e| CameraError::io(&to, e))?;
        }
        Ok(v)
    });
    let _ = std::fs::remove_dir_all(&staging);
    r
}

fn write_stream(staging: &Path, opt: &StreamOptions) -> Result<(Vec<String>, Value), StreamError> {
    let bridge = Bridge::spawn(&opt.bridge)?;
    let label = (opt.format == OutFormat::Ply).then_some(&opt.red);
    let mut map = ClockMap::new();
    let (mut names, mut arrivals, mut latency_ms) = (Vec::new(), Vec::new(), Vec::new());
    let (mut dropped, mut last_intr, mut ended) = (0u64, None, false);
    let mut frame_numbers = Vec::new();
    while (names.len() as u64) < opt.frames {
        let timeout = if names.is_empty() {
            FIRST_FRAME_TIMEOUT
        } else {
            STALL_TIMEOUT
        };
        let fs = match bridge.next(timeout)? {
            Some(Next::Frame(f)) => f,
            Some(Next::End) => {
                ended = true;
                break;
            }
            None => return Err(BridgeError::Stalled(timeout.as_secs_f64()).into()),
        };
        let capture = map.capture_mono_ns(&fs, bridge.playback);
        let c = to_cloud(&fs, opt.magnitude, label)?;
        latency_ms.push((MonoNs::now().0 - capture) as f64 * 1e-6);
        arrivals.push(fs.arrival_mono_ns);
        dropped = fs.dropped;
        frame_numbers.push(fs.frame_number);
        let n = names.len();
        let (name, bytes) = match opt.format {
            OutFormat::Raw => (format!("depth_{n:06}.f32"), vertices_le_bytes(&c.points)),
            OutFormat::Ply => (
                format!("depth_{n:06}.ply"),
                to_ply(&c.points, &c.stem).into_bytes(),
            ),
        };
        let p = staging.join(&name);
        std::fs::write(&p, bytes).map_err(|e| CameraError::io(&p, e))?;
        names.push(name);
        last_intr = Some((c.intrinsics, c.depth_units));
    }
    let (intr, units) =
        last_intr.ok_or_else(|| CameraError::MissingTopic("framesets (none arrived)".into()))?;
    if let Some(end) = bridge.end_json() {
        dropped = dropped.max(end["dropped"].as_u64().unwrap_or(0));
    }
    let p = staging.join("intrinsics.json");
    let text = serde_json::to_string_pretty(&intrinsics_json(&intr, units))
        .map_err(|e| CameraError::BadArgument(e.to_string()))?;
    std::fs::write(&p, text + "\n").map_err(|e| CameraError::io(&p, e))?;
    names.push("intrinsics.json".into());
    let span_s = match (arrivals.first(), arrivals.last()) {
        (Some(a), Some(b)) if b > a => (b - a) as f64 * 1e-9,
        _ => 0.0,
    };
    let frames = frame_numbers.len() as u64;
    let fps = if span_s > 0.0 {
        (frames - 1) as f64 / span_s
    } else {
        0.0
    };
    let v = json!({
        "frames": frames,
        "fps": fps,
        "latency_ms": percentiles(&latency_ms),
        "latency": "device timestamp (mapped by clock_map) -> decimated, deprojected cloud in precut",
        "dropped": dropped + bridge.overwritten(),
        "dropped_by_bridge": dropped,
        "overwritten_in_precut": bridge.overwritten(),
        "device": bridge.hello["device"],
        "playback": bridge.hello["playback"],
        "depth": bridge.hello["depth"],
        "color": bridge.hello["color"],
        "clock_map": map,
        "playback_ended": ended,
        "frame_numbers": frame_numbers,
    });
    let p = staging.join("stream.json");
    let text =
        serde_json::to_string_pretty(&v).map_err(|e| CameraError::BadArgument(e.to_string()))?;
    std::fs::write(&p, text + "\n").map_err(|e| CameraError::io(&p, e))?;
    names.push("stream.json".into());
    Ok((names, v))
}
