//! RealSense input: recordings in, librealsense-exact decimated point clouds out.
//!
//! Layer: may import `rtsetup` (its clock) and the bottom rooms (`error`, `paper`, `progress`);
//! nothing above (no `rt`, `sim`, `cli`).
//!
//! Pipeline, one module per step:
//! - [`bag`] (ROS1 `.bag`, librealsense ≤ 2.57) and [`db3`] (rosbag2 SQLite, ≥ 2.58) walk
//!   the stored messages; [`wire`] decodes their bodies; [`recording`] interprets the
//!   RealSense topic layout (streams, intrinsics, extrinsics, depth units, frames).
//! - [`decimate`]: librealsense's `decimation_filter` on z16 depth, bit for bit.
//! - [`deproject`]: librealsense's x86 (SSE) `pointcloud`, bit for bit.
//! - [`label`]: stem flags from the color image (a configurable HSV red threshold).
//! - [`world`]: camera frame → world frame with a given camera pose; [`joints`]: that pose
//!   from the camera arm's joints (FK ∘ hand–eye), constant or a time series.
//! - [`bridge`]: the live camera, framesets from `python/realsense_bridge.py` (pyrealsense2).
//! - [`replay`]: a recording frame by frame into the core (`Frame`, perception, controller).
//! - [`ply`]: the PLY reader of `precut perceive` (ascii and binary, label or red stem
//!   flag, located errors) and the PLY writer of `precut camera decimate --format ply`.
//! - [`mockup`]: the lab-like test scene behind `fixtures/clouds/` (a ray-cast D415 capture).
//!
//! Promise: no input file makes any of this panic; a bad file is a [`CameraError`] naming
//! what is wrong and where.

pub mod bag;
pub mod bridge;
pub mod db3;
pub mod decimate;
pub mod deproject;
pub mod error;
pub mod export;
pub mod joints;
pub mod label;
pub mod mcap_in;
pub mod mockup;
pub mod ply;
pub mod recording;
pub mod replay;
pub mod stream;
pub mod wire;
pub mod world;

#[cfg(test)]
pub(crate) mod testutil;

pub use error::CameraError;

use serde::Serialize;

/// Opens the recording at `path` for a sequential reader (bag, MCAP): buffered by 64 KiB, with
/// its length [bytes]; the error names the file.
pub(crate) fn open_buffered(
    path: &std::path::Path,
) -> Result<(std::io::BufReader<std::fs::File>, u64), CameraError> {
    let file = std::fs::File::open(path).map_err(|e| CameraError::io(path, e))?;
    let len = file.metadata().map_err(|e| CameraError::io(path, e))?.len();
    Ok((std::io::BufReader::with_capacity(1 << 16, file), len))
}

/// librealsense's lens distortion models (`rs2_distortion`), by their librealsense names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Distortion {
    /// "None".
    None,
    /// "Modified Brown Conrady".
    ModifiedBrownConrady,
    /// "Inverse Brown Conrady".
    InverseBrownConrady,
    /// "Ftheta".
    Ftheta,
    /// "Brown Conrady".
    BrownConrady,
    /// "Kannala Brandt4".
    KannalaBrandt4,
}

impl Distortion {
    const ALL: [Distortion; 6] = [
        Distortion::None,
        Distortion::ModifiedBrownConrady,
        Distortion::InverseBrownConrady,
        Distortion::Ftheta,
        Distortion::BrownConrady,
        Distortion::KannalaBrandt4,
    ];

    /// librealsense's name (`rs2_distortion_to_string`).
    pub fn name(self) -> &'static str {
        match self {
            Distortion::None => "None",
            Distortion::ModifiedBrownConrady => "Modified Brown Conrady",
            Distortion::InverseBrownConrady => "Inverse Brown Conrady",
            Distortion::Ftheta => "Ftheta",
            Distortion::BrownConrady => "Brown Conrady",
            Distortion::KannalaBrandt4 => "Kannala Brandt4",
        }
    }

    /// The model whose librealsense name is `s`, if any.
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|d| d.name() == s)
    }
}

/// A stream's pinhole intrinsics as librealsense holds them (`rs2_intrinsics`, all `f32`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Intrinsics {
    /// Image width [px].
    pub width: u32,
    /// Image height [px].
    pub height: u32,
    /// Focal length, x [px].
    pub fx: f32,
    /// Focal length, y [px].
    pub fy: f32,
    /// Principal point, x [px].
    pub ppx: f32,
    /// Principal point, y [px].
    pub ppy: f32,
    /// Distortion model.
    pub model: Distortion,
    /// Distortion coefficients k1, k2, p1, p2, k3.
    pub coeffs: [f32; 5],
}

impl Intrinsics {
    /// Whether all distortion coefficients are zero.
    pub fn coeffs_zero(&self) -> bool {
        self.coeffs.iter().all(|&c| c == 0.0)
    }
}

/// A rigid transform between two camera streams as librealsense holds it
/// (`rs2_extrinsics`): `p_to = R p_from + t`, `rotation` column-major.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Extrinsics {
    /// Column-major 3×3 rotation.
    pub rotation: [f32; 9],
    /// Translation [m].
    pub translation: [f32; 3],
}

impl Extrinsics {
    /// The identity transform.
    pub const IDENTITY: Extrinsics = Extrinsics {
        rotation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        translation: [0.0; 3],
    };

    /// `self` applied after `first` (`p ↦ self(first(p))`), computed in `f64`.
    pub fn after(&self, first: &Extrinsics) -> Extrinsics {
        let a = self.rot64();
        let b = first.rot64();
        let mut r = [0f32; 9];
        for col in 0..3 {
            for row in 0..3 {
                let v: f64 = (0..3).map(|k| a[k * 3 + row] * b[col * 3 + k]).sum();
                r[col * 3 + row] = v as f32;
            }
        }
        let tb = first.translation.map(f64::from);
        let mut t = [0f32; 3];
        for (row, tr) in t.iter_mut().enumerate() {
            let v: f64 = (0..3).map(|k| a[k * 3 + row] * tb[k]).sum::<f64>()
                + f64::from(self.translation[row]);
            *tr = v as f32;
        }
        Extrinsics {
            rotation: r,
            translation: t,
        }
    }

    /// The inverse transform (`Rᵀ`, `−Rᵀt`), computed in `f64`.
    pub fn inverse(&self) -> Extrinsics {
        let a = self.rot64();
        let mut r = [0f32; 9];
        for col in 0..3 {
            for row in 0..3 {
                r[col * 3 + row] = a[row * 3 + col] as f32;
            }
        }
        let t64 = self.translation.map(f64::from);
        let mut t = [0f32; 3];
        for (row, tr) in t.iter_mut().enumerate() {
            // (Rᵀ t)[row] = Σ_k R[k][row] t[k] = Σ_k a[row*3 + k] t[k]
            let v: f64 = (0..3).map(|k| a[row * 3 + k] * t64[k]).sum();
            *tr = -v as f32;
        }
        Extrinsics {
            rotation: r,
            translation: t,
        }
    }

    fn rot64(&self) -> [f64; 9] {
        self.rotation.map(f64::from)
    }

    /// librealsense's `quat2rot` on a stored ROS quaternion `(x, y, z, w)` (the writer
    /// negates `w` when it stores it, so that this formula, read as column-major, gives back
    /// the stream's rotation).
    pub fn from_ros_transform(translation: [f64; 3], q: [f64; 4]) -> Extrinsics {
        let [x, y, z, w] = q;
        let r = [
            1.0 - 2.0 * y * y - 2.0 * z * z,
            2.0 * x * y + 2.0 * z * w,
            2.0 * x * z - 2.0 * y * w,
            2.0 * x * y - 2.0 * z * w,
            1.0 - 2.0 * x * x - 2.0 * z * z,
            2.0 * y * z + 2.0 * x * w,
            2.0 * x * z + 2.0 * y * w,
            2.0 * y * z - 2.0 * x * w,
            1.0 - 2.0 * x * x - 2.0 * y * y,
        ];
        Extrinsics {
            rotation: r.map(|v| v as f32),
            translation: translation.map(|v| v as f32),
        }
    }
}
