//! Shared by the CLI integration tests: run the built `precut` binary (from the repository root,
//! or in a given folder) under a hard time limit and collect its exit code, stdout and stderr;
//! [`rig`], the two emulated arms the `precut run` tests drive.
#![allow(dead_code)] // each test binary uses its own subset

pub mod rig;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Hard time limit of one run of the binary.
pub const RUN_LIMIT: Duration = Duration::from_secs(20);

pub struct Run {
    pub code: Option<i32>,
    pub stdout: String,
    pub stderr: String,
}

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

pub fn precut(args: &[&str]) -> Run {
    precut_limited(args, RUN_LIMIT)
}

/// [`precut`] with another hard time limit (for runs in real time that take longer).
pub fn precut_limited(args: &[&str], limit: Duration) -> Run {
    let o = precut_output(args, &repo(), limit);
    Run {
        code: o.status.code(),
        stdout: String::from_utf8(o.stdout).expect("stdout is UTF-8"),
        stderr: String::from_utf8(o.stderr).expect("stderr is UTF-8"),
    }
}

/// Runs the binary with `args` in `dir` and collects its output; kills it (by its handle) and
/// panics when it runs longer than `limit`.
pub fn precut_output(args: &[&str], dir: &Path, limit: Duration) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_precut"))
        .args(args)
        .current_dir(dir)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn precut");
    let start = Instant::now();
    loop {
        if child.try_wait().expect("wait").is_some() {
            return child.wait_with_output().expect("output");
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let out = child.wait_with_output().expect("output");
            panic!(
                "precut {args:?} exceeded {limit:?}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}
