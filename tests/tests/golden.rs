//! Issue 6: every golden trace in `fixtures/golden/` replays through the current core with
//! every output equal, bit for bit. A failure here means the core's outputs changed: if the
//! change is intended, regenerate the traces with `tools/regen-golden.sh` and commit them.

use std::path::PathBuf;

use precut_host::golden::verify_file;

fn golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/golden")
}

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
    let mut total = 0;
    for f in &files {
        total += std::fs::metadata(f).unwrap().len();
        let v = verify_file(f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        println!("{}: {v:?}", f.display());
        assert!(
            v.ok,
            "{}: the core's outputs changed: {:?}\n(intended? rerun tools/regen-golden.sh)",
            f.display(),
            v.mismatch
        );
        assert!(v.frames >= 20 && v.cycles >= 500, "{v:?}");
    }
    assert!(total <= 20 << 20, "fixtures/golden/ holds {total} bytes");
}
