//! `precut replay`: recordings through the core's perception, one JSON line per frame.

use precut_core::config::Config;
use precut_core::kinematics::ArmKinematics;
use precut_host::camera::export::{for_each_cloud, for_each_world_cloud};
use precut_host::camera::joints::{pose_of, JointSeries, PoseSource};
use precut_host::camera::label::RedThreshold;
use precut_host::camera::replay::{replay, GripperSource, ReplayOptions};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures")
}

fn real() -> PathBuf {
    fixtures().join("realsense/realsense-d435-single-depth-color-640x480.bag")
}

fn synthetic() -> PathBuf {
    fixtures().join("realsense/synthetic_lz4.bag")
}

fn config() -> Config {
    let bytes = std::fs::read(fixtures().join("config/paper.json")).unwrap();
    Config::from_json(&bytes).unwrap()
}

fn precut(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_precut"))
        .args(args)
        .output()
        .expect("run precut")
}

fn tmp(name: &str, bytes: &[u8]) -> PathBuf {
    let d = std::env::temp_dir().join(format!("precut-replay-it-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let p = d.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// Runs a replay that must succeed; returns its JSON lines.
fn lines(args: &[&str]) -> Vec<Value> {
    lines_and_stderr(args).0
}

/// A successful replay's JSON lines and its stderr (which ends in its `precut replay:` line).
fn lines_and_stderr(args: &[&str]) -> (Vec<Value>, String) {
    let o = precut(args);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{args:?}: {err}");
    assert!(err.contains("precut replay:"), "{err}");
    let lines = String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    (lines, err)
}

/// The keys of a replay line: `frame`, `t_capture` and exactly those `precut perceive`
/// prints (taken from its expected output in fixtures/clouds), plus `ingest` with
/// `--controller`.
fn expected_keys(controller: bool) -> Vec<String> {
    let text =
        std::fs::read_to_string(fixtures().join("clouds/small-ascii.expected.json")).unwrap();
    let perceive: Value = serde_json::from_str(&text).unwrap();
    let mut k = keys(&perceive);
    assert_eq!(k.len(), 16, "{k:?}");
    k.push("frame".into());
    k.push("t_capture".into());
    if controller {
        k.push("ingest".into());
    }
    k.sort();
    k
}

fn keys(v: &Value) -> Vec<String> {
    let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
    k.sort();
    k
}

/// Per frame, what the frame must hold with the identity camera pose (p_c = 0): the valid
/// points, and the stem-labelled ones within stem_range of the camera (n_S), and the
/// labelled ones beyond it (dropped).
fn expected_counts(path: &Path, magnitude: u8, stem_range: f64) -> Vec<(u64, usize, usize, usize)> {
    let mut out = Vec::new();
    for_each_cloud(path, magnitude, Some(&RedThreshold::default()), |c| {
        let (mut valid, mut stem, mut far) = (0, 0, 0);
        for (p, &s) in c.points.iter().zip(&c.stem) {
            if p[2] <= 0.0 {
                continue;
            }
            valid += 1;
            let p = p.map(f64::from);
            let d = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            if s && d <= stem_range {
                stem += 1;
            } else if s {
                far += 1;
            }
        }
        out.push((c.time_ns, valid, stem, far));
        Ok(())
    })
    .unwrap();
    out
}

#[test]
fn real_d435_recording_replays_with_the_perceive_keys() {
    let f = real();
    let v = lines(&[
        "replay",
        f.to_str().unwrap(),
        "--camera-pose",
        "0,0,0,0,0,0,1",
    ]);
    let want = expected_counts(&f, 3, config().perception.stem_range);
    assert_eq!(v.len(), 2);
    assert_eq!(v.len(), want.len());
    for (k, (line, (t_ns, valid, stem, far))) in v.iter().zip(&want).enumerate() {
        assert_eq!(keys(line), expected_keys(false));
        assert_eq!(line["frame"], k as u64);
        assert_eq!(line["t_capture"].as_f64().unwrap(), *t_ns as f64 * 1e-9);
        // The labelled points within stem_range are S; those beyond are dropped; the rest are W − S.
        assert_eq!(line["n_S"].as_u64().unwrap() as usize, *stem);
        assert_eq!(line["n_W"].as_u64().unwrap() as usize, valid - far);
        // This lab recording has no red stem within 0.7 m: the stem cannot be modelled.
        assert_eq!(line["status"], "too_few_stem_points");
        assert!(line["p_sb"].is_null() && line["l"].is_null());
    }
    assert!(v[0]["n_W"].as_u64().unwrap() > 30_000);
}

#[test]
fn a_full_resolution_real_frame_is_over_capacity_and_says_so() {
    // Magnitude 2: 320×240 pixels, more valid points than FRAME_CAP.
    let f = real();
    let (v, err) = lines_and_stderr(&[
        "replay",
        f.to_str().unwrap(),
        "--camera-pose",
        "0,0,0,0,0,0,1",
        "--magnitude",
        "2",
    ]);
    for line in &v {
        assert_eq!(line["status"], "cloud_over_capacity");
        assert_eq!(line["n_W"], precut_core::cloud::FRAME_CAP as u64);
    }
    assert!(!err.contains("refused: 0 frame full"), "{err}");
}

#[test]
fn synthetic_red_region_is_the_stem() {
    // The same command for each recording of the scene.
    let run = |f: &Path| {
        let f = f.to_str().unwrap();
        lines(&[
            "replay",
            f,
            "--camera-pose",
            "0,0,0,0,0,0,1",
            "--magnitude",
            "2",
            "--gripper",
            "0,0.3,0.6",
        ])
    };
    let f = synthetic();
    let v = run(&f);
    let want = expected_counts(&f, 2, config().perception.stem_range);
    assert_eq!(v.len(), 8);
    for (line, (_, valid, stem, far)) in v.iter().zip(&want) {
        assert_eq!(keys(line), expected_keys(false));
        assert_eq!(line["n_S"].as_u64().unwrap() as usize, *stem);
        assert_eq!(line["n_W"].as_u64().unwrap() as usize, valid - far);
        let status = line["status"].as_str().unwrap();
        assert!(
            [
                "ok",
                "no_plane",
                "no_obstacle",
                "no_free_space",
                "too_few_stem_points",
                "stem_cluster_too_small",
                "stem_degenerate"
            ]
            .contains(&status),
            "{status}"
        );
    }
    // The last frame: a plane at 0.6 m whose red rectangle is the stem.
    let last = &v[7];
    assert!(last["n_S"].as_u64().unwrap() > 20);
    assert_eq!(last["status"], "ok");
    let p_sb: Vec<f64> = (0..3).map(|k| last["p_sb"][k].as_f64().unwrap()).collect();
    assert!((p_sb[2] - 0.6).abs() < 1e-3, "{p_sb:?}");
    let l = last["l"].as_f64().unwrap();
    assert!(l > 0.05 && l < 0.5, "{l}");
    // The .db3 of the same scene (librealsense 2.59) gives the same perception, frame by
    // frame (its stamps differ).
    let db3 = fixtures().join("realsense/synthetic.db3");
    let w = run(&db3);
    assert_eq!(w.len(), v.len());
    for (a, b) in v.iter().zip(&w) {
        let (mut a, mut b) = (a.clone(), b.clone());
        a.as_object_mut().unwrap().remove("t_capture");
        b.as_object_mut().unwrap().remove("t_capture");
        assert_eq!(a, b);
    }
}

/// 16 row-major values of FK(q) printed with round-trip precision.
fn fk_pose_arg(q: &[f64; 6]) -> String {
    let t = ArmKinematics::new(&config().arms.camera).fk_matrix(q);
    let m = t.to_homogeneous();
    let mut vals = Vec::new();
    for i in 0..4 {
        for j in 0..4 {
            vals.push(format!("{}", m[(i, j)]));
        }
    }
    vals.join(",")
}

#[test]
fn joints_give_the_same_frames_as_the_explicit_fk_pose_bit_for_bit() {
    let q = [0.3, -1.2, 1.4, -1.9, -1.5, 0.2];
    let qs = q.map(|v| v.to_string()).join(",");
    let f = synthetic();
    let fs = f.to_str().unwrap();
    // Library: the world points of every frame, bit for bit.
    let cfg = config();
    let by_joints = PoseSource::joints(&cfg.arms.camera, q);
    let fixed = PoseSource::Fixed(pose_of(&ArmKinematics::new(&cfg.arms.camera).fk_matrix(&q)));
    let collect = |src: &PoseSource| {
        let mut all = Vec::new();
        for_each_world_cloud(
            &f,
            2,
            &RedThreshold::default(),
            |t| Ok(src.pose_at(t).unwrap()),
            |w| {
                all.push((w.t_capture, w.pose, w.points));
                Ok(())
            },
        )
        .unwrap();
        all
    };
    let (a, b) = (collect(&by_joints), collect(&fixed));
    assert_eq!(a.len(), 8);
    for ((ta, pa, wa), (tb, pb, wb)) in a.iter().zip(&b) {
        assert_eq!(ta.to_bits(), tb.to_bits());
        assert_eq!(pa, pb);
        assert_eq!(wa.len(), wb.len());
        for ((xa, sa), (xb, sb)) in wa.iter().zip(wb) {
            assert_eq!(sa, sb);
            assert_eq!(xa.map(f64::to_bits), xb.map(f64::to_bits));
        }
    }
    // CLI: the same output, byte for byte, from --joints, from --camera-pose FK(q) as a 4×4,
    // and from a constant joints series covering the recording.
    let with_joints = precut(&["replay", fs, "--joints", &qs, "--magnitude", "2"]);
    let with_pose = precut(&[
        "replay",
        fs,
        "--camera-pose",
        &fk_pose_arg(&q),
        "--magnitude",
        "2",
    ]);
    let series = tmp(
        "constant.csv",
        format!("t,q1,q2,q3,q4,q5,q6\n0,{qs}\n1000,{qs}\n").as_bytes(),
    );
    let with_series = precut(&[
        "replay",
        fs,
        "--joints-file",
        series.to_str().unwrap(),
        "--magnitude",
        "2",
    ]);
    for o in [&with_joints, &with_pose, &with_series] {
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    assert!(with_joints.stdout.len() > 100);
    assert_eq!(with_joints.stdout, with_pose.stdout);
    assert_eq!(with_joints.stdout, with_series.stdout);
    // A different pose changes the output (the pose is really used).
    let other = precut(&[
        "replay",
        fs,
        "--joints",
        "0.3,-1.2,1.4,-1.9,-1.5,0.25",
        "--magnitude",
        "2",
    ]);
    assert!(other.status.success());
    assert_ne!(other.stdout, with_joints.stdout);
}

#[test]
fn a_joints_series_is_interpolated_at_each_capture_time() {
    let cfg = config();
    let q0 = [0.0, -1.5, 1.5, -1.5, -1.5, 0.0];
    let q1 = [0.4, -1.1, 1.3, -1.7, -1.2, 0.3];
    // Capture times of the synthetic recording: 1.0 s + 33 ms steps.
    let series = JointSeries::parse_csv(
        "s.csv",
        format!(
            "0.9,{}\n1.3,{}\n",
            q0.map(|v| v.to_string()).join(","),
            q1.map(|v| v.to_string()).join(",")
        )
        .as_bytes(),
    )
    .unwrap();
    let src = PoseSource::series(&cfg.arms.camera, series.clone());
    let mut seen = 0;
    for_each_world_cloud(
        &synthetic(),
        3,
        &RedThreshold::default(),
        |t| {
            let s = (t - 0.9) / (1.3 - 0.9);
            let q: [f64; 6] = std::array::from_fn(|k| q0[k] + s * (q1[k] - q0[k]));
            assert_eq!(series.at(t).unwrap(), q);
            let want = PoseSource::joints(&cfg.arms.camera, q).pose_at(t).unwrap();
            let got = src.pose_at(t).unwrap();
            assert_eq!(got, want);
            seen += 1;
            Ok(got)
        },
        |_| Ok(()),
    )
    .unwrap();
    assert_eq!(seen, 8);
}

#[test]
fn the_controller_ingests_every_frame_and_agrees_with_perceive() {
    let f = synthetic();
    let fs = f.to_str().unwrap();
    let plain = lines(&["replay", fs, "--camera-pose", "0,0,0,0,0,0,1"]);
    let with = lines(&[
        "replay",
        fs,
        "--camera-pose",
        "0,0,0,0,0,0,1",
        "--controller",
    ]);
    assert_eq!(plain.len(), with.len());
    for (p, w) in plain.iter().zip(&with) {
        assert_eq!(keys(w), expected_keys(true));
        assert_eq!(w["ingest"]["report"], "accepted");
        let pi = &w["ingest"]["pair_index"];
        assert_eq!(pi["status"], "complete");
        assert_eq!(pi["pivots"], w["n_S"]);
        let mut w = w.clone();
        w.as_object_mut().unwrap().remove("ingest");
        assert_eq!(p, &w);
    }
    // Library: the controller's percept is perceive's, frame by frame.
    let opt = ReplayOptions {
        magnitude: 3,
        red: RedThreshold::default(),
        pose: PoseSource::joints(&config().arms.camera, [0.1, -1.4, 1.2, -1.3, -1.6, 0.0]),
        gripper: GripperSource::Position([0.0, 0.5, 0.2]),
        controller: true,
        topics: Default::default(),
    };
    let r = replay(&f, &config(), &opt).unwrap();
    assert_eq!(r.frames.len(), 8);
    for fr in &r.frames {
        let ing = fr.ingest.unwrap();
        assert_eq!(ing.report, "accepted");
        assert_eq!(ing.percept, Some(fr.percept));
    }
    // A recording whose frames repeat a capture time would be `stale`: replaying the same
    // recording twice through one controller is not possible from the CLI, so this is the
    // core's contract, tested in the core.
}

fn expect_exit_2(args: &[&str], needle: &str) {
    let o = precut(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert!(err.contains(needle), "{args:?}: {err:?} lacks {needle:?}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(o.stdout.is_empty(), "{args:?}: stdout not empty");
}

#[test]
fn bad_input_exits_2_with_a_named_error_and_prints_nothing() {
    let f = synthetic();
    let fs = f.to_str().unwrap();
    let id = "0,0,0,0,0,0,1";
    // Joints.
    expect_exit_2(&["replay", fs, "--joints", "1,2,3"], "3 values; expected 6");
    expect_exit_2(
        &["replay", fs, "--joints", "0,0,x,0,0,0"],
        "Q3 = \"x\" is not a number",
    );
    expect_exit_2(
        &["replay", fs, "--joints", "0,0,0,0,0,inf"],
        "must be finite",
    );
    // Missing or doubled pose.
    expect_exit_2(&["replay", fs], "--camera-pose");
    expect_exit_2(
        &["replay", fs, "--camera-pose", id, "--joints", "0,0,0,0,0,0"],
        "cannot be used with",
    );
    expect_exit_2(&["replay", fs, "--camera-pose", "1,2,3"], "expected 7");
    // Gripper.
    expect_exit_2(
        &["replay", fs, "--camera-pose", id, "--gripper", "1,2"],
        "X,Y,Z",
    );
    // Unreadable or wrong recordings.
    let missing = std::env::temp_dir().join("precut-no-such-recording.bag");
    expect_exit_2(
        &["replay", missing.to_str().unwrap(), "--camera-pose", id],
        "No such file",
    );
    let junk = tmp("junk.bag", b"PK\x03\x04 not a bag");
    expect_exit_2(
        &["replay", junk.to_str().unwrap(), "--camera-pose", id],
        "not a RealSense recording",
    );
    let bytes = std::fs::read(real()).unwrap();
    let cut = tmp("cut.bag", &bytes[..bytes.len() / 2]);
    expect_exit_2(
        &["replay", cut.to_str().unwrap(), "--camera-pose", id],
        "truncated at byte",
    );
    // Joints files.
    let short = tmp("short.csv", b"0,0,0,0,0,0,0\n1.1,0,0,0,0,0,0\n");
    expect_exit_2(
        &["replay", fs, "--joints-file", short.to_str().unwrap()],
        "outside the joints series [0, 1.1]",
    );
    let bad = tmp("bad.csv", b"0,0,0,0,0,0,0\n5,0,0\n");
    expect_exit_2(
        &["replay", fs, "--joints-file", bad.to_str().unwrap()],
        "line 2: 3 fields",
    );
    let bad_json = tmp(
        "bad.json",
        br#"[{"t": 0, "q": [0, 0, 0, 0, 0, 0]}, {"t": 9}]"#,
    );
    expect_exit_2(
        &["replay", fs, "--joints-file", bad_json.to_str().unwrap()],
        "missing field `q`",
    );
    let nofile = std::env::temp_dir().join("precut-no-such-joints.csv");
    expect_exit_2(
        &["replay", fs, "--joints-file", nofile.to_str().unwrap()],
        "precut-no-such-joints.csv",
    );
    // Configuration.
    let cfg = tmp("cfg.json", b"{\"perception\": 1}");
    expect_exit_2(
        &[
            "replay",
            fs,
            "--camera-pose",
            id,
            "--config",
            cfg.to_str().unwrap(),
        ],
        "cfg.json",
    );
    // Magnitude out of range.
    expect_exit_2(
        &["replay", fs, "--camera-pose", id, "--magnitude", "9"],
        "9",
    );
}

#[test]
fn gripper_joints_give_the_grasping_arm_fk_position() {
    let q = [0.2, -1.0, 1.1, -1.6, -1.4, 0.1];
    let t = ArmKinematics::new(&config().arms.grasp).fk_matrix(&q);
    let p = t.translation.vector;
    let f = synthetic();
    let fs = f.to_str().unwrap();
    let id = "0,0,0,0,0,0,1";
    let qs = q.map(|v| v.to_string()).join(",");
    let ps = format!("{},{},{}", p.x, p.y, p.z);
    let a = precut(&["replay", fs, "--camera-pose", id, "--gripper-joints", &qs]);
    let b = precut(&["replay", fs, "--camera-pose", id, "--gripper", &ps]);
    assert!(a.status.success() && b.status.success());
    assert_eq!(a.stdout, b.stdout);
    expect_exit_2(
        &[
            "replay",
            fs,
            "--camera-pose",
            id,
            "--gripper",
            &ps,
            "--gripper-joints",
            &qs,
        ],
        "cannot be used with",
    );
}
