//! `precut camera info FILE` and `precut camera decimate --in FILE [--magnitude 3] --out DIR
//! [--format raw|ply]`.

use crate::camera::bridge::BridgeOptions;
use crate::camera::export::{self, DecimateOptions, OutFormat};
use crate::camera::label::RedThreshold;
use crate::camera::recording::TopicChoice;
use crate::camera::stream::{stream_to_dir, StreamError, StreamOptions};
use crate::camera::world::CameraPose;
use anyhow::{Context, Result};
use clap::{Args, Subcommand, ValueEnum};
use std::path::PathBuf;

/// RealSense recordings (.bag, .db3, .mcap).
#[derive(Debug, Args)]
pub struct CameraArgs {
    #[command(subcommand)]
    pub command: CameraCommand,
}

#[derive(Debug, Subcommand)]
pub enum CameraCommand {
    /// Streams, resolutions, intrinsics, depth units and frame counts, as JSON.
    Info {
        /// The recording (.bag, .db3 or .mcap).
        file: PathBuf,
        #[command(flatten)]
        topics: TopicArgs,
    },
    /// Decimate and deproject every depth frame exactly as librealsense does.
    Decimate(DecimateArgs),
    /// Frames of a live RealSense (through the pyrealsense2 bridge), written as `decimate`
    /// writes a recording's, plus stream.json (frames, fps, latency_ms, dropped, device).
    Stream(StreamArgs),
}

#[derive(Debug, Args)]
pub struct StreamArgs {
    /// `realsense` (the only camera present) or `realsense:SERIAL`.
    pub source: String,
    /// Play this recording as the device, in real time (librealsense's playback).
    #[arg(long)]
    pub playback: Option<PathBuf>,
    /// Framesets to write (fewer if a recording ends first).
    #[arg(long)]
    pub frames: u64,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Raw)]
    pub format: Format,
    /// Decimation magnitude, 1–8 (librealsense's filter_magnitude).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u8).range(1..=8))]
    pub magnitude: u8,
    /// Python interpreter with pyrealsense2 (default: $PRECUT_REALSENSE_PYTHON, else python3).
    #[arg(long, value_name = "PATH")]
    pub realsense_python: Option<String>,
}

/// Parses `realsense[:SERIAL]`: the serial, if any.
pub fn parse_realsense(s: &str) -> Option<Option<String>> {
    match s.split_once(':') {
        None if s == "realsense" => Some(None),
        Some(("realsense", serial)) if !serial.is_empty() => Some(Some(serial.to_string())),
        _ => None,
    }
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Format {
    /// librealsense's vertex buffer: all points, little-endian f32 x,y,z (`depth_NNNNNN.f32`).
    Raw,
    /// The valid points with their stem label (`depth_NNNNNN.ply`).
    Ply,
}

#[derive(Debug, Args)]
pub struct DecimateArgs {
    /// The recording (.bag, .db3 or .mcap).
    #[arg(long = "in")]
    pub input: PathBuf,
    /// Decimation magnitude, 1–8 (librealsense's filter_magnitude).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u8).range(1..=8))]
    pub magnitude: u8,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Raw)]
    pub format: Format,
    #[command(flatten)]
    pub red: RedArgs,
    /// With --format ply: camera pose T_wc at capture, "x,y,z,qx,qy,qz,qw" [m] or 16
    /// row-major values of a 4x4 matrix; the PLY is then in the world frame.
    #[arg(long, allow_hyphen_values = true)]
    pub camera_pose: Option<String>,
    #[command(flatten)]
    pub topics: TopicArgs,
}

/// The image topics of a `realsense-ros` recording (MCAP), when the ones picked by message
/// type and encoding are not the wanted ones.
/// The stem-red thresholds of the labelling, as flags (`precut camera decimate`, `precut replay`).
#[derive(Debug, Clone, Args)]
pub struct RedArgs {
    /// Stem red: half-width of the hue band around 0° [deg].
    #[arg(long, default_value_t = RedThreshold::default().hue_half_width_deg)]
    pub red_hue_deg: f32,
    /// Stem red: minimum HSV saturation, 0–1.
    #[arg(long, default_value_t = RedThreshold::default().sat_min)]
    pub red_sat_min: f32,
    /// Stem red: minimum HSV value, 0–1.
    #[arg(long, default_value_t = RedThreshold::default().val_min)]
    pub red_val_min: f32,
}

impl RedArgs {
    /// The thresholds, checked ([`RedThreshold::new_checked`]).
    pub fn threshold(&self) -> Result<RedThreshold> {
        RedThreshold::new_checked(self.red_hue_deg, self.red_sat_min, self.red_val_min)
            .map_err(anyhow::Error::msg)
    }
}

#[derive(Debug, Clone, Default, Args)]
pub struct TopicArgs {
    /// Depth image topic (sensor_msgs/msg/Image, 16UC1) of a realsense-ros recording.
    #[arg(long, value_name = "TOPIC")]
    pub depth_topic: Option<String>,
    /// Color image topic (sensor_msgs/msg/Image, rgb8/bgr8) of a realsense-ros recording.
    #[arg(long, value_name = "TOPIC")]
    pub color_topic: Option<String>,
}

impl TopicArgs {
    /// The choice in the camera module's terms.
    pub fn choice(&self) -> TopicChoice {
        TopicChoice {
            depth: self.depth_topic.clone(),
            color: self.color_topic.clone(),
        }
    }
}

pub fn run(args: CameraArgs) -> Result<()> {
    match args.command {
        CameraCommand::Info { file, topics } => {
            let v = export::info(&file, &topics.choice())
                .with_context(|| format!("reading {}", file.display()))?;
            super::print_json(&v)?;
        }
        CameraCommand::Decimate(a) => {
            let red = a.red.threshold()?;
            let opt = DecimateOptions {
                magnitude: a.magnitude,
                format: match a.format {
                    Format::Raw => OutFormat::Raw,
                    Format::Ply => OutFormat::Ply,
                },
                red,
                camera_pose: a
                    .camera_pose
                    .as_deref()
                    .map(CameraPose::parse)
                    .transpose()
                    .map_err(anyhow::Error::msg)?,
                topics: a.topics.choice(),
            };
            let s = export::decimate_to_dir(&a.input, &a.out, &opt)
                .with_context(|| format!("decimating {}", a.input.display()))?;
            for w in &s.warnings {
                eprintln!("warning: {w}");
            }
            super::print_json(&s)?;
            eprintln!(
                "camera decimate: {} frames of {}: {}",
                s.frames,
                a.input.display(),
                super::sim::folder(&s.out_dir)
            );
        }
        CameraCommand::Stream(a) => {
            let bad = |m: String| anyhow::Error::new(super::BadInput(m));
            let serial = parse_realsense(&a.source).ok_or_else(|| {
                bad(format!(
                    "{:?}: expected realsense or realsense:SERIAL",
                    a.source
                ))
            })?;
            if a.frames == 0 {
                return Err(bad("--frames must be at least 1".into()));
            }
            if let Some(p) = &a.playback {
                if !p.is_file() {
                    return Err(bad(format!("--playback {}: not a file", p.display())));
                }
            }
            let opt = StreamOptions {
                bridge: BridgeOptions {
                    python: a.realsense_python,
                    serial,
                    playback: a.playback,
                },
                frames: a.frames,
                magnitude: a.magnitude,
                format: match a.format {
                    Format::Raw => OutFormat::Raw,
                    Format::Ply => OutFormat::Ply,
                },
                red: RedThreshold::default(),
            };
            let v = stream_to_dir(&a.out, &opt).map_err(|e| match &e {
                StreamError::Bridge(b) if b.is_bad_input() => bad(e.to_string()),
                _ => anyhow::Error::new(e),
            })?;
            super::print_json(&v)?;
            eprintln!(
                "camera stream: {} frames at {:.1} fps: {} (stream.json)",
                v["frames"],
                v["fps"].as_f64().unwrap_or(f64::NAN),
                super::sim::folder(&a.out)
            );
        }
    }
    Ok(())
}
