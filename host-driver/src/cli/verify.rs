//! `precut verify FILE`: replay a golden trace's inputs through the core and compare every
//! output bit for bit. Prints a JSON summary (`frames`, `cycles`, `ok`); exit 0 when every
//! output matches; exit 1 at the first mismatch (the summary's `mismatch` and a line on stderr
//! give the cycle, time, field and both values); exit 2 when the file cannot be read or is
//! malformed (the message names the record and byte offset).

use std::path::PathBuf;
use std::process::ExitCode;

use crate::golden;

/// Arguments of `precut verify`.
#[derive(Clone, Debug, clap::Args)]
pub struct Args {
    /// The trace written by `precut record`.
    #[arg(value_name = "FILE")]
    pub file: PathBuf,
}

/// `main`'s arm.
pub fn main(args: &Args) -> ExitCode {
    match golden::verify_file(&args.file) {
        Ok(v) => {
            let mut summary = serde_json::json!({ "file": args.file.display().to_string() });
            if let (Some(o), Ok(serde_json::Value::Object(m))) =
                (summary.as_object_mut(), serde_json::to_value(&v))
            {
                o.extend(m);
            }
            if let Err(e) = crate::cli::print_json(&summary) {
                eprintln!("error: cannot write the summary: {e}");
                return ExitCode::from(2);
            }
            match &v.mismatch {
                None => ExitCode::SUCCESS,
                Some(m) => {
                    eprintln!(
                        "mismatch at {} cycle {} (t = {} s): {}: recorded {}, replayed {}",
                        m.call, m.cycle, m.t, m.field, m.recorded, m.replayed
                    );
                    ExitCode::from(1)
                }
            }
        }
        Err(e) => {
            eprintln!("error: {}: {e}", args.file.display());
            ExitCode::from(2)
        }
    }
}
