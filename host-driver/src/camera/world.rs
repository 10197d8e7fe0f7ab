//! Camera frame → world frame with the camera pose at capture.
//!
//! The pose is `T_wc` (camera → world): `p_w = R_wc p_c + t_wc`, in `f64`. It comes from the
//! command line (`--camera-pose`) or from the camera arm's joints through the core's forward
//! kinematics and the configuration's hand–eye transform (`T_wc = T_wb · FK(q_c) · T_ec`,
//! [`super::joints::PoseSource`]).

/// A rigid camera pose `T_wc`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    /// Row-major rotation `R_wc`.
    pub rotation: [[f64; 3]; 3],
    /// Translation `t_wc` [m].
    pub translation: [f64; 3],
}

impl CameraPose {
    /// The identity pose (world = camera frame).
    pub const IDENTITY: CameraPose = CameraPose {
        rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        translation: [0.0; 3],
    };

    /// Parses `x,y,z,qx,qy,qz,qw` (position [m] and unit quaternion, normalized here) or 16
    /// values of a row-major homogeneous 4×4 matrix whose last row is `0 0 0 1` and whose
    /// rotation block is orthonormal (to 1e-6).
    pub fn parse(s: &str) -> Result<CameraPose, String> {
        let v: Vec<f64> = s
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|p| !p.is_empty())
            .map(|p| {
                p.parse::<f64>()
                    .map_err(|_| format!("camera pose: {p:?} is not a number"))
            })
            .collect::<Result<_, _>>()?;
        if v.iter().any(|x| !x.is_finite()) {
            return Err("camera pose: values must be finite".into());
        }
        match v.len() {
            7 => {
                let n = (v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]).sqrt();
                if n < 1e-9 {
                    return Err("camera pose: the quaternion is zero".into());
                }
                Ok(CameraPose {
                    rotation: rotation_of([v[3] / n, v[4] / n, v[5] / n, v[6] / n]),
                    translation: [v[0], v[1], v[2]],
                })
            }
            16 => {
                if v[12] != 0.0 || v[13] != 0.0 || v[14] != 0.0 || v[15] != 1.0 {
                    return Err("camera pose: the 4x4 matrix's last row must be 0 0 0 1".into());
                }
                let r = [[v[0], v[1], v[2]], [v[4], v[5], v[6]], [v[8], v[9], v[10]]];
                for i in 0..3 {
                    for j in 0..3 {
                        let d: f64 = (0..3).map(|k| r[i][k] * r[j][k]).sum();
                        let want = if i == j { 1.0 } else { 0.0 };
                        if (d - want).abs() > 1e-6 {
                            return Err("camera pose: the rotation block is not orthonormal".into());
                        }
                    }
                }
                Ok(CameraPose {
                    rotation: r,
                    translation: [v[3], v[7], v[11]],
                })
            }
            n => Err(format!(
                "camera pose: {n} values; expected 7 (x,y,z,qx,qy,qz,qw) or 16 (row-major 4x4)"
            )),
        }
    }

    /// `p_w = R p_c + t`.
    pub fn apply(&self, p: [f32; 3]) -> [f64; 3] {
        let p = p.map(f64::from);
        let r = &self.rotation;
        let t = &self.translation;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + t[2],
        ]
    }
}

/// The rotation of a unit quaternion `(x, y, z, w)` (Hamilton, as ROS), row-major.
pub fn rotation_of(q: [f64; 4]) -> [[f64; 3]; 3] {
    let [x, y, z, w] = q;
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - z * w),
            2.0 * (x * z + y * w),
        ],
        [
            2.0 * (x * y + z * w),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - x * w),
        ],
        [
            2.0 * (x * z - y * w),
            2.0 * (y * z + x * w),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// The valid points (z > 0) of a labelled vertex buffer in the world frame, with their stem
/// flags — the shape `precut_core::cloud::Frame::push(point, is_stem)` takes.
pub fn to_world(points: &[[f32; 3]], stem: &[bool], pose: &CameraPose) -> Vec<([f64; 3], bool)> {
    points
        .iter()
        .enumerate()
        .filter(|(_, p)| p[2] > 0.0)
        .map(|(k, &p)| (pose.apply(p), stem.get(k).copied().unwrap_or(false)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternion_and_matrix_forms_agree() {
        // 90 deg about z, then shifted.
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let a = CameraPose::parse(&format!("1,2,3,0,0,{s},{s}")).unwrap();
        let b = CameraPose::parse("0 -1 0 1  1 0 0 2  0 0 1 3  0 0 0 1").unwrap();
        let pa = a.apply([1.0, 0.0, 0.0]);
        let pb = b.apply([1.0, 0.0, 0.0]);
        for k in 0..3 {
            assert!((pa[k] - pb[k]).abs() < 1e-12);
        }
        assert!((pa[0] - 1.0).abs() < 1e-12 && (pa[1] - 3.0).abs() < 1e-12);
        assert!(CameraPose::parse("1,2,3").is_err());
        assert!(CameraPose::parse("0,0,0,0,0,0,0").is_err());
        assert!(CameraPose::parse("2 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1").is_err());
        let w = to_world(
            &[[0.0, 0.0, 0.0], [1.0, 0.0, 1.0]],
            &[true, true],
            &CameraPose::IDENTITY,
        );
        assert_eq!(w, vec![([1.0, 0.0, 1.0], true)]);
    }
}
