//! precut's camera path against librealsense itself.
//!
//! The references in `fixtures/realsense/` were produced by `tools/realsense_reference.py`
//! with pyrealsense2 (2.56.5 for `.bag`, 2.59.1 for `.db3`): librealsense played each
//! recording back, ran `decimation_filter` (magnitudes 2–8) and `pointcloud`, and stored the
//! vertex buffers (synthetic recordings) or their FNV-1a-64 hashes (the real D435 file).

use precut_host::camera::export::for_each_cloud;
use precut_host::camera::label::RedThreshold;
use precut_host::camera::recording::read_info;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/realsense")
}

fn reference(stem: &str) -> Value {
    let p = fixtures().join(format!("{stem}.ref.json"));
    serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap()
}

fn out_dir(tag: &str) -> PathBuf {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    let d = std::env::temp_dir().join(format!(
        "precut-camera-it-{}-{tag}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn precut(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_precut"))
        .args(args)
        .output()
        .expect("run precut")
}

/// `precut camera decimate --in input --magnitude m --out out --format format` and `extra`.
fn decimate(input: &Path, m: u8, out: &Path, format: &str, extra: &[&str]) -> std::process::Output {
    let (input, out, m) = (
        input.to_str().unwrap(),
        out.to_str().unwrap(),
        m.to_string(),
    );
    let mut args = vec!["camera", "decimate", "--in", input, "--magnitude", &m];
    args.extend(["--out", out, "--format", format]);
    args.extend(extra);
    precut(&args)
}

fn f32_of(v: &Value) -> f32 {
    v.as_f64().expect("number") as f32
}

/// LZ4 / uncompressed v4 bags, an uncompressed v3 bag, the `.db3`, and LZ4 bags with Inverse Brown Conrady (applied)
/// and non-zero Brown Conrady (ignored) depth distortion.
const SYNTHETIC: [(&str, &str); 6] = [
    ("synthetic_lz4", "bag"),
    ("synthetic_none", "bag"),
    ("synthetic_v3", "bag"),
    ("synthetic", "db3"),
    ("synthetic_ibc", "bag"),
    ("synthetic_bc", "bag"),
];

/// `precut camera decimate --format raw` equals librealsense's vertex buffers, bit for bit,
/// for LZ4 and uncompressed `.bag` (file version 4) and `.db3`, magnitudes 2–8, and
/// `intrinsics.json` equals librealsense's decimated intrinsics.
#[test]
fn synthetic_recordings_match_librealsense_bit_for_bit() {
    for (stem, ext) in SYNTHETIC {
        let input = fixtures().join(format!("{stem}.{ext}"));
        let r = reference(stem);
        let frames = r["frame_count"].as_u64().unwrap();
        for m in 2..=8u8 {
            let dir = out_dir(stem);
            let o = decimate(&input, m, &dir, "raw", &[]);
            assert!(
                o.status.success(),
                "{stem} m{m}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            let mut got = Vec::new();
            for k in 0..frames {
                got.extend(std::fs::read(dir.join(format!("depth_{k:06}.f32"))).unwrap());
            }
            assert!(!dir.join(format!("depth_{frames:06}.f32")).exists());
            // A second run into the same directory in the other format leaves only its own.
            if m == 2 {
                let o = decimate(&input, 2, &dir, "ply", &[]);
                assert!(o.status.success());
                assert!(!dir.join("depth_000000.f32").exists());
                assert!(dir.join("depth_000000.ply").exists());
                let o = decimate(&input, 2, &dir, "raw", &[]);
                assert!(o.status.success());
                assert!(!dir.join("depth_000000.ply").exists());
            }
            let want = std::fs::read(fixtures().join(format!("{stem}.m{m}.f32"))).unwrap();
            assert_eq!(got.len(), want.len(), "{stem} m{m}: length");
            if let Some(k) = (0..got.len()).find(|&k| got[k] != want[k]) {
                panic!("{stem} m{m}: first differing byte {k} (point {})", k / 12);
            }
            let ij: Value = serde_json::from_str(
                &std::fs::read_to_string(dir.join("intrinsics.json")).unwrap(),
            )
            .unwrap();
            let ri = &r["decimated_intrinsics"][m.to_string()];
            for key in ["width", "height"] {
                assert_eq!(ij[key], ri[key], "{stem} m{m} {key}");
            }
            for key in ["fx", "fy", "ppx", "ppy"] {
                assert_eq!(
                    f32_of(&ij[key]).to_bits(),
                    f32_of(&ri[key]).to_bits(),
                    "{stem} m{m} {key}"
                );
            }
            assert_eq!(f32_of(&ij["depth_units"]), f32_of(&r["depth_units"]));
            let _ = std::fs::remove_dir_all(&dir);
        }
    }
}

fn fnv1a64(b: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &x in b {
        h = (h ^ x as u64).wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// The real D435 recording (file version 3, LZ4, option names with spaces): vertex buffers
/// hash the same as librealsense's for magnitudes 2–8, and its description matches.
#[test]
fn real_d435_recording_matches_librealsense() {
    let stem = "realsense-d435-single-depth-color-640x480";
    let input = fixtures().join(format!("{stem}.bag"));
    let r = reference(stem);
    let info = read_info(&input).unwrap();
    assert_eq!(info.file_version, Some(3));
    assert_eq!(info.chunk_compressions, vec!["lz4".to_string()]);
    assert_eq!(info.depth_units, Some(f32_of(&r["depth_units"])));
    let di = info.depth().unwrap().intrinsics.unwrap();
    let rd = &r["depth_intrinsics"];
    assert_eq!((di.width, di.height), (640, 480));
    for (got, key) in [
        (di.fx, "fx"),
        (di.fy, "fy"),
        (di.ppx, "ppx"),
        (di.ppy, "ppy"),
    ] {
        assert_eq!(got.to_bits(), f32_of(&rd[key]).to_bits(), "{key}");
    }
    let e = info.depth_to_color.unwrap();
    let re = &r["depth_to_color"];
    for k in 0..9 {
        assert!((e.rotation[k] - f32_of(&re["rotation"][k])).abs() < 1e-6);
    }
    for k in 0..3 {
        assert!((e.translation[k] - f32_of(&re["translation"][k])).abs() < 1e-6);
    }
    for m in 2..=8u8 {
        let want: Vec<String> = r["fnv1a64"][m.to_string()]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap().to_string())
            .collect();
        let mut got = Vec::new();
        for_each_cloud(&input, m, None, |c| {
            got.push(format!(
                "{:016x}",
                fnv1a64(&precut_host::camera::deproject::vertices_le_bytes(
                    &c.points
                ))
            ));
            Ok(())
        })
        .unwrap();
        assert_eq!(got, want, "magnitude {m}");
    }
}

/// `precut camera info` on the real file: JSON with the streams, resolutions, intrinsics,
/// depth units and frame counts.
#[test]
fn camera_info_prints_the_description() {
    let input = fixtures().join("realsense-d435-single-depth-color-640x480.bag");
    let o = precut(&["camera", "info", input.to_str().unwrap()]);
    assert!(o.status.success());
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["file_version"], 3);
    assert_eq!(v["depth_frames"], 2);
    assert_eq!(v["container"], "rosbag1");
    let depth = v["streams"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["stream"] == "Depth")
        .unwrap();
    assert_eq!(
        (depth["width"].as_u64(), depth["height"].as_u64()),
        (Some(640), Some(480))
    );
    assert_eq!(depth["encoding"], "mono16");
    assert_eq!(depth["intrinsics"]["model"], "Brown Conrady");
    assert_eq!(f32_of(&v["depth_units"]), 0.001);
}

/// The depth→color extrinsics precut composes from the recorded poses equal librealsense's
/// `get_extrinsics_to` (to 1e-6: the `.db3` stores them as 6-decimal text).
#[test]
fn extrinsics_match_playback() {
    for (stem, ext) in SYNTHETIC {
        let info = read_info(&fixtures().join(format!("{stem}.{ext}"))).unwrap();
        let r = reference(stem);
        let e = info.depth_to_color.expect("extrinsics");
        for k in 0..9 {
            let want = f32_of(&r["depth_to_color"]["rotation"][k]);
            assert!((e.rotation[k] - want).abs() < 1e-6, "{stem} r{k}");
        }
        for k in 0..3 {
            let want = f32_of(&r["depth_to_color"]["translation"][k]);
            assert!((e.translation[k] - want).abs() < 1e-6, "{stem} t{k}");
        }
        let ci = info.color().unwrap().intrinsics.unwrap();
        assert_eq!(ci.fx, f32_of(&r["color_intrinsics"]["fx"]));
        assert_eq!(
            info.depth().unwrap().frames,
            r["frame_count"].as_u64().unwrap()
        );
    }
}

/// Stem labels on the known red rectangle: on the constant-depth frame, every point whose
/// color pixel (projected independently here, in f64) lies inside the rectangle by a pixel
/// is stem, every point outside it by a pixel is not.
#[test]
fn stem_labels_follow_the_red_region() {
    for (stem, ext) in SYNTHETIC {
        let input = fixtures().join(format!("{stem}.{ext}"));
        let r = reference(stem);
        let bx: Vec<f64> = r["red_box"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let rot: Vec<f64> = (0..9)
            .map(|k| r["depth_to_color"]["rotation"][k].as_f64().unwrap())
            .collect();
        let tr: Vec<f64> = (0..3)
            .map(|k| r["depth_to_color"]["translation"][k].as_f64().unwrap())
            .collect();
        let ci = &r["color_intrinsics"];
        let (fx, fy, ppx, ppy) = (
            ci["fx"].as_f64().unwrap(),
            ci["fy"].as_f64().unwrap(),
            ci["ppx"].as_f64().unwrap(),
            ci["ppy"].as_f64().unwrap(),
        );
        let mut last = None;
        for_each_cloud(&input, 2, Some(&RedThreshold::default()), |c| {
            last = Some((c.points, c.stem));
            Ok(())
        })
        .unwrap();
        let (points, labels) = last.unwrap();
        let (mut inside, mut outside, mut stem_count) = (0, 0, 0);
        for (p, &is_stem) in points.iter().zip(labels.iter()) {
            if p[2] <= 0.0 {
                assert!(!is_stem);
                continue;
            }
            let p = p.map(f64::from);
            let q: Vec<f64> = (0..3)
                .map(|row| rot[row] * p[0] + rot[3 + row] * p[1] + rot[6 + row] * p[2] + tr[row])
                .collect();
            let u = q[0] / q[2] * fx + ppx;
            let v = q[1] / q[2] * fy + ppy;
            stem_count += is_stem as usize;
            if u > bx[0] + 1.0 && u < bx[2] - 1.0 && v > bx[1] + 1.0 && v < bx[3] - 1.0 {
                assert!(is_stem, "{stem}: ({u}, {v}) is inside the red box");
                inside += 1;
            } else if u < bx[0] - 1.0 || u > bx[2] + 1.0 || v < bx[1] - 1.0 || v > bx[3] + 1.0 {
                assert!(!is_stem, "{stem}: ({u}, {v}) is outside the red box");
                outside += 1;
            }
        }
        assert!(
            inside > 20 && outside > 100 && stem_count >= inside,
            "{stem}: {inside} {outside}"
        );
    }
}

/// The world-frame clouds for replay: valid points only, shifted by the pose, labels kept,
/// capture times increasing.
#[test]
fn world_clouds_for_replay() {
    use precut_host::camera::export::for_each_world_cloud;
    use precut_host::camera::world::CameraPose;
    let input = fixtures().join("synthetic_lz4.bag");
    let pose = CameraPose::parse("0.5,0,0,0,0,0,1").unwrap();
    let mut camera = Vec::new();
    for_each_cloud(&input, 3, Some(&RedThreshold::default()), |c| {
        camera.push(c);
        Ok(())
    })
    .unwrap();
    let mut world = Vec::new();
    for_each_world_cloud(
        &input,
        3,
        &RedThreshold::default(),
        |_| Ok(pose),
        |w| {
            world.push(w);
            Ok(())
        },
    )
    .unwrap();
    assert_eq!(camera.len(), world.len());
    for (c, w) in camera.iter().zip(world.iter()) {
        let valid: Vec<usize> = (0..c.points.len())
            .filter(|&k| c.points[k][2] > 0.0)
            .collect();
        assert_eq!(valid.len(), w.points.len());
        for (&k, (p, stem)) in valid.iter().zip(w.points.iter()) {
            assert_eq!(*stem, c.stem[k]);
            assert!((p[0] - (c.points[k][0] as f64 + 0.5)).abs() < 1e-12);
            assert_eq!(p[2], c.points[k][2] as f64);
        }
    }
    assert!(world.windows(2).all(|w| w[0].t_capture < w[1].t_capture));
    assert!(world.last().unwrap().points.iter().any(|(_, s)| *s));
}

/// The PLY output carries the labels.
#[test]
fn ply_output_has_stem_labels() {
    let input = fixtures().join("synthetic_lz4.bag");
    let dir = out_dir("ply");
    let o = decimate(&input, 2, &dir, "ply", &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(s["stem_points"].as_u64().unwrap() > 0);
    let ply = std::fs::read_to_string(dir.join("depth_000007.ply")).unwrap();
    assert!(ply.starts_with("ply\nformat ascii 1.0\n"));
    assert!(ply.lines().any(|l| l.ends_with(" 1")) && ply.lines().any(|l| l.ends_with(" 0")));
    let _ = std::fs::remove_dir_all(&dir);
    // With a camera pose the PLY is in the world frame: here a pure shift by (1, 2, 3) m.
    let o = decimate(&input, 2, &dir, "ply", &["--camera-pose", "1,2,3,0,0,0,1"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let world = std::fs::read_to_string(dir.join("depth_000007.ply")).unwrap();
    let first = |t: &str| -> Vec<f64> {
        let body = t.split("end_header\n").nth(1).unwrap();
        body.lines()
            .next()
            .unwrap()
            .split(' ')
            .take(3)
            .map(|v| v.parse().unwrap())
            .collect()
    };
    let (c, w) = (first(&ply), first(&world));
    for k in 0..3 {
        assert!(
            (w[k] - c[k] - [1.0, 2.0, 3.0][k]).abs() < 1e-6,
            "{c:?} {w:?}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn expect_bad_input(file: &Path, needle: &str) {
    let dir = out_dir("bad");
    let o = precut(&[
        "camera",
        "decimate",
        "--in",
        file.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{}: {err}", file.display());
    assert!(
        err.contains(needle),
        "{}: {err:?} lacks {needle:?}",
        file.display()
    );
    assert!(!err.contains("panicked"));
    // Nothing half-written: the output directory holds no frame.
    let left: Vec<_> = std::fs::read_dir(&dir)
        .map(|d| d.flatten().collect())
        .unwrap_or_default();
    assert!(left.is_empty(), "{left:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

fn scratch(name: &str, bytes: &[u8]) -> PathBuf {
    let d = out_dir("scratch");
    std::fs::create_dir_all(&d).unwrap();
    let p = d.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

#[test]
fn bad_files_exit_2_with_a_clear_error_and_write_nothing() {
    let real =
        std::fs::read(fixtures().join("realsense-d435-single-depth-color-640x480.bag")).unwrap();
    let none = std::fs::read(fixtures().join("synthetic_none.bag")).unwrap();
    let db3 = std::fs::read(fixtures().join("synthetic.db3")).unwrap();
    expect_bad_input(
        &scratch("magic.bag", b"PK\x03\x04 hello"),
        "not a RealSense recording",
    );
    expect_bad_input(&scratch("empty.bag", b""), "not a RealSense recording");
    expect_bad_input(
        &scratch("cut.bag", &real[..real.len() / 2]),
        "truncated at byte",
    );
    expect_bad_input(
        &scratch("cut-none.bag", &none[..none.len() - 1000]),
        "truncated at byte",
    );
    // A flipped byte inside an LZ4 chunk.
    let mut flipped = real.clone();
    flipped[100_000] ^= 0x55;
    expect_bad_input(&scratch("flip.bag", &flipped), "chunk at byte");
    // Uncompressed chunks can be edited in place: an encoding precut does not decode…
    let enc = String::from_utf8_lossy(&none).into_owned();
    assert!(enc.contains("mono16"));
    let bad_enc: Vec<u8> = replace_all(&none, b"\x06\x00\x00\x00mono16", b"\x06\x00\x00\x00yuv422");
    expect_bad_input(
        &scratch("enc.bag", &bad_enc),
        "unsupported encoding \"yuv422\"",
    );
    // …and a bag without its depth-units topics and without image-carried units.
    let no_units = replace_all(&none, b"Depth_Units/value", b"Depth_Unitz/value");
    let no_units = strip_image_units(&no_units);
    expect_bad_input(&scratch("units.bag", &no_units), "missing topic");
    expect_bad_input(
        &scratch("cut.db3", &db3[..db3.len() / 2]),
        "rosbag2 database",
    );
    let missing = std::env::temp_dir().join("precut-no-such-file.bag");
    expect_bad_input(&missing, "No such file");
}

fn replace_all(hay: &[u8], from: &[u8], to: &[u8]) -> Vec<u8> {
    assert_eq!(from.len(), to.len());
    let mut out = hay.to_vec();
    let mut n = 0;
    let mut k = 0;
    while k + from.len() <= out.len() {
        if &out[k..k + from.len()] == from {
            out[k..k + from.len()].copy_from_slice(to);
            n += 1;
            k += from.len();
        } else {
            k += 1;
        }
    }
    assert!(n > 0, "pattern not found");
    out
}

/// Zeroes the trailing depth-units float of every depth image in an uncompressed v4 bag
/// (librealsense, like precut, then falls back to the option topic).
fn strip_image_units(bag: &[u8]) -> Vec<u8> {
    let units = 0.0001f32.to_le_bytes();
    let mut out = bag.to_vec();
    // Each 53x29 mono16 image body ends with `data` (3074 bytes) then the 4-byte units.
    let len = (53u32 * 29 * 2).to_le_bytes();
    let mut k = 0;
    let mut n = 0;
    while k + 4 <= out.len() {
        if out[k..k + 4] == len {
            let end = k + 4 + 53 * 29 * 2;
            if end + 4 <= out.len() && out[end..end + 4] == units {
                out[end..end + 4].copy_from_slice(&[0; 4]);
                n += 1;
            }
        }
        k += 1;
    }
    assert!(n >= 8, "found {n} image units");
    out
}

/// Seeded mutations of the `.db3` (SQLite pages, CDR bodies, PNGs): never a panic.
#[test]
fn fuzz_mutated_db3_never_panics() {
    let base = std::fs::read(fixtures().join("synthetic.db3")).unwrap();
    let mut state: u64 = 0x1234_5678_9abc_def1;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let p = scratch("fuzz.db3", &base);
    for _ in 0..150 {
        let mut b = base.clone();
        for _ in 0..1 + next() % 8 {
            let i = (next() % b.len() as u64) as usize;
            b[i] ^= 1 << (next() % 8);
        }
        std::fs::write(&p, &b).unwrap();
        let r = for_each_cloud(&p, 3, Some(&RedThreshold::default()), |_| Ok(()));
        if let Err(e) = r {
            assert!(!e.to_string().is_empty());
        }
    }
}
