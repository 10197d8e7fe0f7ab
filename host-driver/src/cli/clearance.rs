//! `precut clearance --q-camera Q1,…,Q6 --q-grasp Q1,…,Q6 [--config FILE]`: the capsule model
//! of both arms and the cell at one pair of joint positions, and its closest pair.
//!
//! Prints one JSON object:
//! - `min_distance_m`: the smallest surface distance over every checked pair [m] (negative:
//!   overlap), `pair`: its two shapes as `"<arm>.<name>"` (`camera.tool`, `grasp.wrist_3`,
//!   `cell.ground`), `witness`: the closest points on their two surfaces (world frame [m]);
//! - `min_arm_clearance_m`, `min_self_clearance_m`, `min_cell_clearance_m` (`null` without
//!   cell shapes): the minimum per category, and `stop`: below `clearance.clearance_stop`;
//! - `capsules`: every capsule, `{"arm", "name", "a", "b", "radius"}` with `a`, `b` in the
//!   world frame [m] (`arm` is `camera`, `grasp` or `cell`), and `half_spaces`:
//!   `{"name", "point", "normal"}` (unit outward normal).
//!
//! The computation is the core's ([`precut_core::clearance::measure`] on the core's
//! kinematics); the configuration is `--config`, else `fixtures/config/paper.json` (built in).

use std::path::PathBuf;

use precut_core::clearance::{self, ArmFrames, Capsule, ShapeId};
use precut_core::config::Config;
use precut_core::kinematics::ArmKinematics;
use precut_core::safety::Arm;
use precut_core::Vec3;
use serde_json::{json, Value};

use super::kinematics::{config_or_paper, parse_vec6, KinematicsError};

/// Arguments of `precut clearance`.
#[derive(Clone, Debug, clap::Args)]
pub struct Args {
    /// Camera arm joint positions q1,…,q6 [rad], comma-separated.
    #[arg(
        long = "q-camera",
        value_name = "Q1,...,Q6",
        allow_hyphen_values = true
    )]
    pub q_camera: String,
    /// Grasping arm joint positions q1,…,q6 [rad], comma-separated.
    #[arg(long = "q-grasp", value_name = "Q1,...,Q6", allow_hyphen_values = true)]
    pub q_grasp: String,
    /// Configuration file (JSON, as fixtures/config/paper.json).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

fn arr(v: &Vec3) -> [f64; 3] {
    [v[0], v[1], v[2]]
}

fn label(id: &ShapeId, cfg: &Config) -> String {
    format!("{}.{}", id.owner(), id.name(&cfg.clearance))
}

fn capsule_json(arm: &str, name: &str, c: &Capsule) -> Value {
    json!({ "arm": arm, "name": name, "a": arr(&c.a), "b": arr(&c.b), "radius": c.radius })
}

fn finite_or_null(x: f64) -> Value {
    if x.is_finite() {
        json!(x)
    } else {
        Value::Null
    }
}

/// The library function behind the subcommand: the JSON object for the camera arm at `q_c` and
/// the grasping arm at `q_g` [rad] under `cfg`.
pub fn clearance(cfg: &Config, q_c: &[f64; 6], q_g: &[f64; 6]) -> Value {
    let fc = ArmFrames::of(&ArmKinematics::new(&cfg.arms.camera), q_c);
    let fg = ArmFrames::of(&ArmKinematics::new(&cfg.arms.grasp), q_g);
    let rep = clearance::measure(&cfg.clearance, &fc, &fg);
    let min = rep.min();
    let mut capsules = Vec::new();
    for (arm, frames) in [(Arm::Camera, &fc), (Arm::Grasp, &fg)] {
        let caps = clearance::arm_capsules(frames, &cfg.clearance, arm);
        for (link, cap) in clearance::Link::ALL.iter().zip(caps.iter()) {
            capsules.push(capsule_json(arm.as_str(), link.as_str(), cap));
        }
    }
    for s in cfg.clearance.cell_capsules.as_slice() {
        let cap = Capsule {
            a: Vec3::from(s.a),
            b: Vec3::from(s.b),
            radius: s.radius,
        };
        capsules.push(capsule_json("cell", s.name.as_str(), &cap));
    }
    let half_spaces: Vec<Value> = cfg
        .clearance
        .cell_half_spaces
        .as_slice()
        .iter()
        .map(|h| {
            let n = Vec3::from(h.normal).normalize();
            json!({ "name": h.name.as_str(), "point": h.point, "normal": arr(&n) })
        })
        .collect();
    json!({
        "min_distance_m": min.distance,
        "pair": [label(&min.a, cfg), label(&min.b, cfg)],
        "witness": [arr(&min.witness_a), arr(&min.witness_b)],
        "min_arm_clearance_m": rep.min_arm.distance,
        "min_self_clearance_m": rep.min_self.distance,
        "min_cell_clearance_m": finite_or_null(rep.min_cell.distance),
        "stop": rep.stop,
        "capsules": capsules,
        "half_spaces": half_spaces,
    })
}

/// Runs `precut clearance`: parse, load the configuration, call [`clearance`].
pub fn run(args: &Args) -> Result<Value, KinematicsError> {
    let q_c = parse_vec6("q-camera", &args.q_camera)?;
    let q_g = parse_vec6("q-grasp", &args.q_grasp)?;
    let cfg = config_or_paper(args.config.as_deref())?;
    Ok(clearance(&cfg, &q_c, &q_g))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::paper::CONFIG as PAPER_CONFIG;
    use precut_core::clearance::segment_closest;

    fn v3(v: &Value) -> Vec3 {
        Vec3::new(
            v[0].as_f64().unwrap(),
            v[1].as_f64().unwrap(),
            v[2].as_f64().unwrap(),
        )
    }

    /// The printed capsules agree with the printed minimum: the named pair's capsules give the
    /// distance, the witnesses lie on their surfaces, and no printed arm–arm pair is closer.
    #[test]
    fn the_printed_capsules_agree_with_the_printed_minimum() {
        let cfg = Config::from_json(PAPER_CONFIG.as_bytes()).unwrap();
        let mut x: u64 = 0x1234_5678_9ABC_DEF1;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            ((x >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * std::f64::consts::PI
        };
        for _ in 0..300 {
            let q_c: [f64; 6] = std::array::from_fn(|_| next());
            let q_g: [f64; 6] = std::array::from_fn(|_| next());
            let out = clearance(&cfg, &q_c, &q_g);
            let caps = out["capsules"].as_array().unwrap();
            assert_eq!(caps.len(), 18);
            let find = |label: &str| {
                caps.iter().find(|c| {
                    format!(
                        "{}.{}",
                        c["arm"].as_str().unwrap(),
                        c["name"].as_str().unwrap()
                    ) == label
                })
            };
            let d = out["min_distance_m"].as_f64().unwrap();
            let pair = out["pair"].as_array().unwrap();
            let (wa, wb) = (v3(&out["witness"][0]), v3(&out["witness"][1]));
            if d > 0.0 {
                assert!(((wa - wb).norm() - d).abs() < 1e-9);
            }
            for (label, w) in [
                (pair[0].as_str().unwrap(), wa),
                (pair[1].as_str().unwrap(), wb),
            ] {
                if let Some(c) = find(label) {
                    let seg = segment_closest(&w, &w, &v3(&c["a"]), &v3(&c["b"]));
                    if d > 0.0 {
                        assert!((seg.distance - c["radius"].as_f64().unwrap()).abs() < 1e-9);
                    }
                } else {
                    assert_eq!(label, "cell.ground");
                    assert!(w[2].abs() < 1e-12, "witness on the ground plane");
                }
            }
            // Brute force over the printed arm–arm capsules.
            let arm_min = out["min_arm_clearance_m"].as_f64().unwrap();
            let mut brute = f64::INFINITY;
            for a in caps.iter().filter(|c| c["arm"] == "camera") {
                for b in caps.iter().filter(|c| c["arm"] == "grasp") {
                    let s = segment_closest(&v3(&a["a"]), &v3(&a["b"]), &v3(&b["a"]), &v3(&b["b"]));
                    let dist =
                        s.distance - a["radius"].as_f64().unwrap() - b["radius"].as_f64().unwrap();
                    brute = brute.min(dist);
                }
            }
            assert!((brute - arm_min).abs() < 1e-12, "{brute} vs {arm_min}");
            assert!(d <= arm_min);
        }
    }

    #[test]
    fn cell_shapes_print_and_read_back() {
        let text = PAPER_CONFIG.replacen(
            r#""cell_capsules": []"#,
            r#""cell_capsules": [["pole", [0.5, 0.5, 0.0], [0.5, 0.5, 2.0], 0.04]]"#,
            1,
        );
        let cfg = Config::from_json(text.as_bytes()).unwrap();
        let v = super::super::check_config::config_json(&cfg).unwrap();
        assert_eq!(
            v["clearance"]["cell_capsules"],
            json!([["pole", [0.5, 0.5, 0.0], [0.5, 0.5, 2.0], 0.04]])
        );
        let back = Config::from_json(serde_json::to_string(&v).unwrap().as_bytes()).unwrap();
        assert_eq!(back, cfg);
        let out = clearance(&cfg, &[0.0; 6], &[0.0; 6]);
        let caps = out["capsules"].as_array().unwrap();
        assert_eq!(caps.len(), 19);
        assert_eq!(caps[18]["arm"], "cell");
        assert_eq!(caps[18]["name"], "pole");
    }

    #[test]
    fn bad_input_names_the_flag() {
        let args = Args {
            q_camera: "0,0,0,0,0".into(),
            q_grasp: "0,0,0,0,0,0".into(),
            config: None,
        };
        let e = run(&args).unwrap_err();
        assert_eq!(
            e.to_string(),
            "--q-camera: expected 6 comma-separated numbers, got 5"
        );
        let args = Args {
            q_camera: "0,0,0,0,0,0".into(),
            q_grasp: "0,0,0,x,0,0".into(),
            config: None,
        };
        assert!(run(&args)
            .unwrap_err()
            .to_string()
            .contains("--q-grasp: value 4"));
        let args = Args {
            q_camera: "0,0,0,0,0,0".into(),
            q_grasp: "0,0,0,0,0,0".into(),
            config: Some(PathBuf::from("/nonexistent/precut.json")),
        };
        assert!(run(&args)
            .unwrap_err()
            .to_string()
            .contains("cannot read config"));
    }
}
