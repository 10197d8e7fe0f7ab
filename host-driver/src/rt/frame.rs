//! What a camera source is to the camera thread of `precut run`: the [`FrameSource`] trait, the
//! arms' state it sees ([`ArmView`]), the two errors that stop the loop, and the decimation of
//! recorded and live frames. The sources (`source`, `simsource`, `realsense`) import it; it
//! imports none of them.

use precut_core::cloud::Frame;
use precut_core::Vec3;

/// What the camera thread knows of the arms: the newest state the control thread published.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ArmView {
    /// Loop time of the state [s].
    pub t: f64,
    pub q_c: [f64; 6],
    pub q_g: [f64; 6],
    /// The controller's last measured camera position (the pair-index centre) [m].
    pub p_c_last: Option<Vec3>,
}

/// A camera: fills one frame at a time at its own rate.
pub trait FrameSource: Send {
    /// Called once with the arms' initial joints [rad], before the loop; returns the task's
    /// initial ROI center p_r0 [m] if the source knows it (a detector, a scene file).
    fn start(&mut self, q_c0: &[f64; 6], q_g0: &[f64; 6]) -> anyhow::Result<Option<Vec3>>;

    /// Waits (bounded, at most one camera period) until the next capture is due, so that the
    /// caller can then take the arms' newest state for [`FrameSource::next_frame`] (a source
    /// that captures at a fixed rate sees the arms as they are at the capture). Default: no
    /// wait.
    fn wait_until_due(&mut self, _now: &dyn Fn() -> f64) {}

    /// Waits (bounded, at most one camera period) until the next frame is due and fills
    /// `frame` with it, stamped with `now()` [s, loop clock] at capture. `Ok(false)`: the
    /// source has ended.
    fn next_frame(
        &mut self,
        frame: &mut Frame,
        view: &ArmView,
        now: &dyn Fn() -> f64,
    ) -> anyhow::Result<bool>;

    /// What the frame that [`FrameSource::next_frame`] filled last was built from (the
    /// simulated camera's depth image, intrinsics and pose), for a recorder to store it
    /// compactly. Default: `None`, the source has no depth image (its frame is stored as
    /// points).
    fn depth_source(&self) -> Option<crate::sim::runner::DepthSource<'_>> {
        None
    }

    /// The source's own statistics for the run's `--stats` (e.g. the live camera's clock
    /// mapping). Default: none.
    fn stats(&self) -> Option<serde_json::Value> {
        None
    }
}

/// A [`FrameSource::next_frame`] error: the camera is gone (its process exited, its stream
/// ended inside a message, or it stalled). The loop stops both arms with `camera_lost`.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct CameraLost(pub String);

/// A [`FrameSource::next_frame`] error: the camera sent a message that does not decode. The
/// loop stops both arms with `camera_bad_message`.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct CameraBadMessage(pub String);

/// Decimation magnitude of a recording: 848×480 depth → 284×160 (the core's `FRAME_CAP`).
pub const RECORDING_MAGNITUDE: u8 = 3;
