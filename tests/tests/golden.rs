//! Every golden trace in `fixtures/golden/` replays through the current core with every output
//! equal, bit for bit. A failure here means the core's outputs changed: if the change is
//! intended, regenerate the traces with `tools/regen-golden.sh` and commit them.
//!
//! The set covers what it is there for: the scenes' reach/unveil phase, and one trace for each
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
        names.iter().any(|n| n == "mockup-vine") && names.len() >= 3,
        "{names:?}"
    );
    for (stem, _) in FAULTS {
        assert!(names.iter().any(|n| n == stem), "{stem}.trace is missing");
    }
    let mut total = 0;
    for (f, name) in files.iter().zip(&names) {
        total += std::fs::metadata(f).unwrap().len();
        let v = verify_file(f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        println!("{}: {v:?}", f.display());
        assert!(
            v.ok,
            "{}: the core's outputs changed: {:?}\n(intended? rerun tools/regen-golden.sh)",
            f.display(),
            v.mismatch
        );
        assert_eq!(v.truncated, None, "{}", f.display());
        match FAULTS.iter().find(|(stem, _)| stem == name) {
            Some((_, fault)) => {
                // Its own fault, latched first (the core keeps the first fault it latches).
                assert_eq!(
                    v.faults_seen,
                    [*fault],
                    "{name} latches another fault: {v:?}"
                );
                assert!(v.phases_seen.contains(&"fault"), "{name}: {v:?}");
            }
            None => assert!(v.frames >= 20 && v.cycles >= 500, "{v:?}"),
        }
    }
    assert!(total <= 25 << 20, "fixtures/golden/ holds {total} bytes");
}
