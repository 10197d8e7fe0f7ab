//! `precut run --camera realsense --playback FILE` end to end: the pyrealsense2 bridge plays a
//! recording as the device, the binary runs the whole loop against two real-time emulators in
//! this process (127.0.0.1, 127.0.0.2), and killing the bridge mid-run stops both arms with
//! `camera_lost`.
//!
//! These tests need an interpreter with PyPI pyrealsense2 (`PRECUT_REALSENSE_PYTHON`) and a
//! recording (`PRECUT_REALSENSE_RECORDING`, ≥ 4 s), which `tests/interop/run_realsense_bridge.sh`
//! installs and writes; that script runs them (`--ignored`) in `.ci/run`.

mod common;

use std::sync::Mutex;
use std::time::{Duration, Instant};

use common::rig::{Rig, Q_C0};
use precut_core::kinematics::ArmKinematics;
use precut_host::rt::source::load_config;

/// The bound of the issue: both arms at rest within 100 ms of the bridge's death.
const STOP_BOUND: Duration = Duration::from_millis(100);

static SERIAL: Mutex<()> = Mutex::new(());

fn env(name: &str) -> String {
    std::env::var(name)
        .unwrap_or_else(|_| panic!("{name} is not set: run tests/interop/run_realsense_bridge.sh"))
}

/// The rig with the bridge playing the recording as the camera, and the ROI 0.6 m ahead of
/// the camera, so that the reach phase moves the camera arm.
fn start(extra: &[&str]) -> Rig {
    let cfg = load_config(None).unwrap();
    let t = ArmKinematics::new(&cfg.arms.camera).fk_matrix(&Q_C0);
    let z = t.rotation.matrix().column(2).into_owned();
    let roi = t.translation.vector + z * 0.6;
    let roi = format!("{},{},{}", roi.x, roi.y, roi.z);
    let camera = [
        "--camera",
        "realsense",
        "--playback",
        &env("PRECUT_REALSENSE_RECORDING"),
        "--realsense-python",
        &env("PRECUT_REALSENSE_PYTHON"),
        "--roi-center",
        &roi,
    ];
    Rig::start(&camera, extra)
}

/// The bridge: the child process of `precut run` running Python.
fn bridge_pid(rig: &Rig) -> i32 {
    let pid = rig.pid();
    let t0 = Instant::now();
    loop {
        let mut kids = Vec::new();
        if let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) {
            for t in tasks.flatten() {
                if let Ok(s) = std::fs::read_to_string(t.path().join("children")) {
                    kids.extend(s.split_whitespace().filter_map(|x| x.parse::<i32>().ok()));
                }
            }
        }
        if let [k] = kids.as_slice() {
            return *k;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "no bridge process: {kids:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
#[ignore = "needs pyrealsense2: run by tests/interop/run_realsense_bridge.sh"]
fn a_run_on_a_played_back_recording_adopts_its_frames() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let stats_path = std::env::var("PRECUT_REALSENSE_STATS").unwrap_or_else(|_| {
        std::env::temp_dir()
            .join(format!("precut-rs-stats-{}.json", std::process::id()))
            .to_string_lossy()
            .into_owned()
    });
    let mut rig = start(&["--duration", "2", "--stats", &stats_path]);
    let (code, summary, err) = rig.finish();
    assert_eq!(code, 0, "{summary} stderr: {err}");
    assert_eq!(summary["fault"], serde_json::Value::Null, "{summary}");
    // 2 s at the recording's 30 FPS, less the start: well over 30 frames.
    assert!(
        summary["frames_adopted"].as_u64().unwrap() >= 30,
        "{summary}"
    );
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats_path).unwrap()).unwrap();
    let lat = &stats["frame_latency_ms"];
    assert!(lat["p50"].as_f64().unwrap() > 0.0, "{stats}");
    assert!(lat["p50"].as_f64() <= lat["max"].as_f64(), "{stats}");
    assert_eq!(stats["camera"]["source"], "realsense", "{stats}");
    assert_eq!(
        stats["camera"]["clock_map"]["mode"], "min_offset",
        "{stats}"
    );
    assert!(
        stats["camera"]["framesets"].as_u64().unwrap() >= 30,
        "{stats}"
    );
    assert_eq!(Rig::qd(&rig.cam), [0.0; 6]);
    assert!(!rig.cam.with(|e| e.robot.program_running()));
    assert!(!rig.grasp().with(|e| e.robot.program_running()));
    eprintln!("frame latency (device timestamp -> adopted by the control thread) [ms]: {lat}");
}

#[test]
#[ignore = "needs pyrealsense2: run by tests/interop/run_realsense_bridge.sh"]
fn killing_the_bridge_stops_both_arms_with_camera_lost() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut rig = start(&["--duration", "30"]);
    rig.wait_camera_moving();
    std::thread::sleep(Duration::from_millis(200));
    let bridge = bridge_pid(&rig);
    let t0 = Instant::now();
    // SAFETY: kill(2) on the bridge, our child's child, by its PID.
    unsafe { libc::kill(bridge, libc::SIGKILL) };
    let rest = Rig::time_to_rest(&rig.cam, t0);
    let (code, summary, err) = rig.finish();
    assert!(rest <= STOP_BOUND, "camera arm at rest after {rest:?}");
    assert_eq!(code, 17, "{summary} {err}");
    assert_eq!(summary["fault"], "camera_lost", "{summary}");
    assert!(err.contains("stopped both arms"), "{err}");
    assert_eq!(Rig::qd(rig.grasp()), [0.0; 6]);
    assert!(!rig.cam.with(|e| e.robot.program_running()));
    eprintln!("camera_lost: camera arm at rest {rest:?} after the bridge was killed");
}
