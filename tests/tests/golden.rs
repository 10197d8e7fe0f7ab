//! Every golden trace in `fixtures/golden/` replays through the current core with every output
//! equal, bit for bit. A failure here means the core's outputs changed: if the change is
//! intended, regenerate the traces with `tools/regen-golden.sh` and commit them.
//!
//! The set covers what it is there for: the scenes' reach/unveil phase, a whole run of the
//! mock-up through reach, bimanual and pre-cut (`mockup-vine-whole`), and one trace for each
//! fault the core latches (`fault-<name>.trace`, which must latch that fault). What is compared
//! is what each trace carries; nothing here depends on a value of the core's outputs.

use std::path::PathBuf;

use precut_host::golden::verify_file;

fn golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/golden")
}

/// The fixtures of the core's faults: file stem, the fault's name in the telemetry.
const FAULTS: [(&str, &str); 6] = [
    ("fault-non-finite", "non_finite_measurement"),
    ("fault-time-backwards", "time_backwards"),
    ("fault-frame-timeout", "frame_timeout"),
    ("fault-force-limit", "force_limit"),
    ("fault-joint-margin", "joint_limit_camera"),
    ("fault-clearance", "clearance"),
];

#[test]
fn every_golden_trace_verifies() {
    let mut files: Vec<PathBuf> = std::fs::read_dir(golden_dir())
        .expect("fixtures/golden/")
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "trace"))
        .collect();
    files.sort();
    let names: Vec<String> = files
        .iter()
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    assert!(
        names.iter().any(|n| n == "mockup-vine")
            && names.iter().any(|n| n == "mockup-vine-whole")
            && names.len() >= 4,
        "{names:?}"
    );
    for (stem, _) in FAULTS {
        assert!(names.iter().any(|n| n == stem), "{stem}.trace is missing");
    }
    // Every trace is checked, and every failing one named, before the test fails.
    let mut total = 0;
    let mut failed = Vec::new();
    for (f, name) in files.iter().zip(&names) {
        total += std::fs::metadata(f).unwrap().len();
        let check = std::panic::catch_unwind(|| check_trace(f, name));
        if check.is_err() {
            failed.push(name.clone());
        }
    }
    assert!(total <= 25 << 20, "fixtures/golden/ holds {total} bytes");
    assert!(failed.is_empty(), "failing golden traces: {failed:?}");
}

/// What each trace must show (panics with the reason).
fn check_trace(f: &std::path::Path, name: &str) {
    let v = verify_file(f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
    println!("{}: {v:?}", f.display());
    assert!(
        v.ok,
        "{}: the core's outputs changed: {:?}\n(intended? rerun tools/regen-golden.sh)",
        f.display(),
        v.mismatch
    );
    assert_eq!(v.truncated, None, "{}", f.display());
    // Written by this build's recorder: format 3, every frame stored as its depth image.
    assert_eq!((v.format, v.compact_frames), (3, v.frames), "{name}: {v:?}");
    match FAULTS.iter().find(|(stem, _)| *stem == name) {
        Some((_, fault)) => {
            // Its own fault, latched first (the core keeps the first fault it latches).
            assert_eq!(
                v.faults_seen,
                [*fault],
                "{name} latches another fault: {v:?}"
            );
            assert!(v.phases_seen.contains(&"fault"), "{name}: {v:?}");
        }
        None if name == "mockup-vine-whole" => {
            assert_eq!(v.phases_seen, ["reach", "bimanual", "precut"], "{v:?}");
            assert!(v.faults_seen.is_empty(), "{v:?}");
        }
        None => assert!(v.frames >= 20 && v.cycles >= 500, "{v:?}"),
    }
}

/// A damaged fixture (a flipped byte inside a chunk of compact frames, a cut, a wrong version)
/// is an error naming the record and the byte (`precut verify` exits 2 on it), never a panic.
#[test]
fn a_damaged_fixture_is_a_located_error() {
    let good = std::fs::read(golden_dir().join("mockup-vine.trace")).unwrap();
    let mut flipped = good.clone();
    let mid = good.len() / 2;
    flipped[mid] ^= 0x20;
    let mut version = good.clone();
    version[8] = 9;
    for (what, bytes) in [
        ("flipped", &flipped[..]),
        ("cut", &good[..mid]),
        ("version", &version[..]),
    ] {
        let e = precut_host::golden::verify(bytes)
            .err()
            .unwrap_or_else(|| panic!("{what}: accepted"))
            .to_string();
        assert!(e.contains("byte"), "{what}: {e}");
        if what != "version" {
            assert!(e.starts_with("record "), "{what}: {e}");
        }
    }
}
