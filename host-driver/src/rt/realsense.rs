//! `--camera realsense[:SERIAL]`: the live RealSense as the loop's camera, through the
//! pyrealsense2 bridge ([`crate::camera::bridge`]), with `--playback FILE` a recording played
//! by librealsense as the device.
//!
//! Each frameset: decimated (magnitude [`super::frame::RECORDING_MAGNITUDE`]), deprojected and
//! labelled as a recording's frames are, placed in the world with the camera arm's pose at
//! delivery, and stamped with its capture time: the device timestamp mapped to the host's
//! monotonic clock ([`ClockMap`]), in the loop's clock. The bridge exiting, a stall, or a torn
//! message is [`CameraLost`]; a malformed message is [`CameraBadMessage`]; the loop turns them
//! into the faults `camera_lost` and `camera_bad_message`.

use std::time::{Duration, Instant};

use precut_core::cloud::Frame;
use precut_core::config::Config;
use precut_core::kinematics::ArmKinematics;
use precut_core::Vec3;

use super::frame::{ArmView, CameraBadMessage, CameraLost, FrameSource, RECORDING_MAGNITUDE};
use crate::camera::bridge::{to_cloud, Bridge, BridgeError, BridgeOptions, ClockMap, Next};
use crate::camera::label::RedThreshold;
use crate::rtsetup::MonoNs;

/// No frameset for this long after the first one: the camera counts as lost (the D415 sends
/// 30 per second; a USB reset of librealsense takes about a second).
pub const STALL: Duration = Duration::from_secs(2);
/// Before the first frameset (a recording's playback starts after its index is read).
pub const FIRST_FRAME: Duration = Duration::from_secs(20);
/// Longest single wait inside `next_frame`.
const SLICE: Duration = Duration::from_millis(100);

pub struct RealSenseSource {
    bridge: Bridge,
    kin_c: ArmKinematics,
    kin_g: ArmKinematics,
    stem_range: f64,
    red: RedThreshold,
    map: ClockMap,
    last: Option<Instant>,
    started: Instant,
    frames: u64,
    dropped: u64,
}

impl RealSenseSource {
    /// Starts the bridge and completes its handshake (a missing pyrealsense2, no device or a
    /// wrong serial is an error here, before anything moves).
    pub fn new(cfg: &Config, opt: &BridgeOptions) -> Result<Self, BridgeError> {
        let bridge = Bridge::spawn(opt)?;
        eprintln!(
            "precut: realsense bridge pid {} on {}",
            bridge.pid(),
            bridge.hello["device"]
        );
        Ok(RealSenseSource {
            bridge,
            kin_c: ArmKinematics::new(&cfg.arms.camera),
            kin_g: ArmKinematics::new(&cfg.arms.grasp),
            stem_range: cfg.perception.stem_range,
            red: RedThreshold::default(),
            map: ClockMap::new(),
            last: None,
            started: Instant::now(),
            frames: 0,
            dropped: 0,
        })
    }
}

impl FrameSource for RealSenseSource {
    fn start(&mut self, _q_c0: &[f64; 6], _q_g0: &[f64; 6]) -> anyhow::Result<Option<Vec3>> {
        self.started = Instant::now();
        // The camera does not know where the grape is: --roi-center gives it.
        Ok(None)
    }

    fn next_frame(
        &mut self,
        frame: &mut Frame,
        view: &ArmView,
        now: &dyn Fn() -> f64,
    ) -> anyhow::Result<bool> {
        let fs = loop {
            let since = self.last.unwrap_or(self.started);
            let limit = if self.last.is_some() {
                STALL
            } else {
                FIRST_FRAME
            };
            match self.bridge.next(SLICE) {
                Ok(Some(Next::Frame(f))) => break f,
                Ok(Some(Next::End)) => return Ok(false),
                Ok(None) if since.elapsed() > limit => {
                    return Err(CameraLost(
                        BridgeError::Stalled(since.elapsed().as_secs_f64()).to_string(),
                    )
                    .into())
                }
                Ok(None) => {}
                Err(e @ BridgeError::Malformed { .. }) => {
                    return Err(CameraBadMessage(e.to_string()).into())
                }
                Err(e) => return Err(CameraLost(e.to_string()).into()),
            }
        };
        self.last = Some(Instant::now());
        let capture = self.map.capture_mono_ns(&fs, self.bridge.playback);
        let c = to_cloud(&fs, RECORDING_MAGNITUDE, Some(&self.red))
            .map_err(|e| CameraBadMessage(format!("frameset {}: {e}", fs.frame_number)))?;
        self.frames += 1;
        self.dropped = fs.dropped;
        let t_wc = self.kin_c.fk_matrix(&view.q_c);
        let p_g = self.kin_g.fk_matrix(&view.q_g).translation.vector;
        let p_c = t_wc.translation.vector;
        // The capture in the loop's clock: now, minus how long ago the mapped capture was.
        let age = (MonoNs::now().0 - capture).max(0) as f64 * 1e-9;
        if frame.begin(now() - age, p_c, p_g, self.stem_range).is_err() {
            return Ok(true);
        }
        for (p, is_stem) in c.points.iter().zip(&c.stem) {
            if p[2] > 0.0 {
                let v =
                    t_wc * nalgebra::Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                let _ = frame.push(v.coords, *is_stem);
            }
        }
        Ok(true)
    }

    fn stats(&self) -> Option<serde_json::Value> {
        Some(serde_json::json!({
            "source": "realsense",
            "device": self.bridge.hello["device"],
            "playback": self.bridge.hello["playback"],
            "framesets": self.frames,
            "dropped_by_bridge": self.dropped,
            "overwritten_in_precut": self.bridge.overwritten(),
            "clock_map": self.map,
        }))
    }
}
