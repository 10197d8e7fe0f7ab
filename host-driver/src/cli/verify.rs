//! `precut verify FILE [--json]`: replay a golden trace's inputs through the core and compare
//! every output bit for bit. Prints a JSON summary; exit 0 when every output matches; exit 1
//! at the first mismatch (the summary and a line on stderr give the record, cycle, time,
//! field and both values); exit 2 when the file cannot be read or is malformed (the message
//! names the record index and the byte offset; with `--json` also as JSON on stdout).
//!
//! `--json` prints exactly {`format` (`v1`, `v2` or `v3-compact`), `records`, `frames`, `cycles`, `phases_seen`,
//! `faults_seen`, `truncated`, `result`, `first_mismatch`}: `result` is `ok`, `mismatch` or
//! `error`; `first_mismatch` is `null` or {`record`, `cycle`, `t`, `field`, `expected`,
//! `got`} (`expected`: the recorded value, `got`: the replayed one); `truncated` is `null`
//! or {`cycle`, `why`}. On exit 2 it adds `error` (the message).

use std::path::PathBuf;
use std::process::ExitCode;

use serde_json::json;

use crate::golden::{self, Verified};

/// Arguments of `precut verify`.
#[derive(Clone, Debug, clap::Args)]
pub struct Args {
    /// The trace written by `precut record`, `precut sim --record` or `precut run --record`.
    #[arg(value_name = "FILE")]
    pub file: PathBuf,
    /// Print the fixed set of keys (see the module documentation).
    #[arg(long)]
    pub json: bool,
}

/// The name of a format version in `--json`: `v1`, `v2` (frames as points) or `v3-compact`
/// (frames as their depth image where it rebuilds them, else as points).
pub fn format_name(version: u32) -> String {
    match version {
        3 => "v3-compact".to_string(),
        v => format!("v{v}"),
    }
}

/// The `--json` object of a replay.
pub fn json_of(v: &Verified) -> serde_json::Value {
    json!({
        "format": format_name(v.format),
        "records": v.records,
        "frames": v.frames,
        "cycles": v.cycles,
        "phases_seen": v.phases_seen,
        "faults_seen": v.faults_seen,
        "truncated": v.truncated,
        "result": if v.ok { "ok" } else { "mismatch" },
        "first_mismatch": v.mismatch.as_ref().map(|m| json!({
            "record": m.record,
            "cycle": m.cycle,
            "t": m.t,
            "field": m.field,
            "expected": m.recorded,
            "got": m.replayed,
        })),
    })
}

/// Replays the trace at `path`; on a terminal with a bar of the bytes read (a long trace
/// takes a while).
fn verify_with_bar(path: &std::path::Path) -> Result<Verified, golden::TraceError> {
    let f = golden::open_trace(path)?;
    if !crate::progress::on_terminal() {
        return golden::verify(f);
    }
    let len = f.metadata().map(|m| m.len()).unwrap_or(0);
    let pb = crate::progress::bar(
        len,
        "precut verify [{bar:40}] {binary_bytes}/{binary_total_bytes} {elapsed}",
        true,
    );
    let r = golden::verify(pb.wrap_read(f));
    pb.finish_and_clear();
    r
}

/// `main`'s arm.
pub fn main(args: &Args) -> ExitCode {
    match verify_with_bar(&args.file) {
        Ok(v) => {
            let summary = if args.json {
                json_of(&v)
            } else {
                let mut summary = json!({ "file": args.file.display().to_string() });
                if let (Some(o), Ok(serde_json::Value::Object(m))) =
                    (summary.as_object_mut(), serde_json::to_value(&v))
                {
                    o.extend(m);
                }
                summary
            };
            if let Err(e) = crate::cli::print_json(&summary) {
                eprintln!("error: cannot write the summary: {e}");
                return ExitCode::from(2);
            }
            match &v.mismatch {
                None => ExitCode::SUCCESS,
                Some(m) => {
                    eprintln!(
                        "mismatch at record {} ({} cycle {}, t = {} s): {}: recorded {}, replayed {}",
                        m.record, m.call, m.cycle, m.t, m.field, m.recorded, m.replayed
                    );
                    ExitCode::from(1)
                }
            }
        }
        Err(e) => {
            if args.json {
                let _ = crate::cli::print_json(&json!({
                    "result": "error",
                    "error": e.to_string(),
                }));
            }
            eprintln!("error: {}: {e}", args.file.display());
            ExitCode::from(2)
        }
    }
}
