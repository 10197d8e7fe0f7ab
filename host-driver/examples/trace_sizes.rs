//! The bytes a trace's frames take, apart from its cycles: re-encodes the frames of FILE alone,
//! once as format 3 (compact frames where the file has them) and once as format 2 (points),
//! and its cycles alone, each as a chunked body at zlib level 9, and prints the sizes as JSON.
//!
//! `cargo run -p precut-host --example trace_sizes -- FILE`

use std::io::Cursor;

use precut_host::golden::format::{Compression, Record, TraceReader, TraceWriter};

fn main() -> anyhow::Result<()> {
    let path = std::env::args()
        .nth(1)
        .ok_or_else(|| anyhow::anyhow!("usage: trace_sizes FILE"))?;
    let mut r = TraceReader::new(std::fs::File::open(&path)?)?;
    let mut h = r.header().clone();
    h.compression = Compression::Chunked(9);
    let new = || TraceWriter::with_version(Cursor::new(Vec::new()), &h, 3);
    let (mut steps, mut frames_v3) = (new()?, new()?);
    let mut frames_v2 = TraceWriter::with_version(Cursor::new(Vec::new()), &h, 2)?;
    let (mut n_frames, mut n_cycles) = (0u64, 0u64);
    while let Some(rec) = r.next_record()? {
        match &rec {
            Record::Step { .. } => {
                n_cycles += 1;
                steps.record(&rec)?
            }
            Record::Ingest { .. } | Record::Adopt { .. } => {
                n_frames += 1;
                frames_v3.record(&rec)?;
                frames_v2.record(&rec)?;
            }
            Record::End { .. } => {}
        }
    }
    let len = |w: TraceWriter<Cursor<Vec<u8>>>| -> anyhow::Result<u64> {
        Ok(w.finish()?.into_inner().len() as u64)
    };
    let (b3, b2, bs) = (len(frames_v3)?, len(frames_v2)?, len(steps)?);
    let per = |b: u64| (b as f64 / n_frames.max(1) as f64).round();
    println!(
        "{}",
        serde_json::json!({
            "file": path,
            "frames": n_frames,
            "compact_frames": r.compact_frames(),
            "cycles": n_cycles,
            "frames_bytes_v3": b3,
            "frames_bytes_v2": b2,
            "cycles_bytes": bs,
            "bytes_per_frame_v3": per(b3),
            "bytes_per_frame_v2": per(b2),
            "bytes_per_cycle": (bs as f64 / n_cycles.max(1) as f64).round(),
        })
    );
    Ok(())
}
