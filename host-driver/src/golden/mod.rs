//! Golden per-cycle traces: every input the core's `Controller` received in a simulated run and
//! every output it produced, so that a later build can replay the inputs and prove its outputs
//! are the same, bit for bit (`precut record`, `precut verify`).
//!
//! Layer: may import `sim`, `camera`, `report` and the bottom rooms (`error`, `paper`, `progress`);
//! nothing above (`rt` and `cli` call it).
//!
//! # File format, version 1
//!
//! (Read by this build; written with `precut record --format 1`.)
//!
//! All integers little-endian; every `f64` is stored as its IEEE-754 bits (`u64`), so values
//! round-trip exactly (−0.0, subnormals, NaN payloads included).
//!
//! **Header** (never compressed):
//!
//! | offset | size | field |
//! | --- | --- | --- |
//! | 0 | 8 | magic `PRECUTGT` |
//! | 8 | 4 | format version (`u32`, 1) |
//! | 12 | 4 | body compression (`u32`: 0 none, 1 zlib) |
//! | 16 | 8 | ingest records (frames) (`u64`) |
//! | 24 | 8 | step records (cycles) (`u64`) |
//! | 32 | 8 | simulator seed (`u64`, information) |
//! | 40 | 8 | simulated duration asked for [s] (`f64`, information) |
//! | 48 | 24 | p_r0, the initial ROI center given to `Controller::new` [m] (3 × `f64`) |
//! | 72 | 4 + n | scene name (`u32` length ≤ 4096, UTF-8) |
//! | … | 4 + n | configuration given to `Controller::new` (`u32` length ≤ 1 MiB, JSON in the layout of `fixtures/config/paper.json`; the recorder checks that it reads back to the same bits) |
//!
//! **Body** (from the end of the header to the end of the file; with compression 1, one zlib
//! stream of it, RFC 1950, Adler-32 checked): records in call order, each starting with a kind
//! byte.
//!
//! - `F` (0x46), one `ingest_frame(frame, t)` call: `t`, the frame's capture time, p_c (3),
//!   p_g (3), stem range (`f64`s); the drop counters non-finite, stem-out-of-range, frame-full,
//!   stem-full (4 × `u32`, each ≤ 2^20); n_S and n_W − n_S (`u32`, ≤ `STEM_CAP`, sum ≤
//!   `FRAME_CAP`); the points, stem points S then the rest, in push order, as byte planes: with
//!   c = 3·n_W coordinates (x, y, z of each point), byte k (k = 0 … 7, least significant first)
//!   of coordinate i is at `k·c + i`; then the outputs.
//! - `S` (0x53), one `step(meas, t)` call: `t`, q_c, qd_c, q_g, qd_g (6 each), f (3) (28 ×
//!   `f64`); then the outputs.
//! - `E` (0x45), last: the frame and cycle counts again (2 × `u64`). Nothing may follow.
//!
//! **Outputs**: a `u16` count (≤ 4096), then each value as a type byte and its payload: 1 `f64`
//! (8 bytes of bits), 2 integer (`u64`), 3 bool (one byte, 0 or 1), 4 text (`u8` length, UTF-8).
//! The values are what [`fields::command`] and [`fields::ingest`] list, in their order: the
//! whole `Command` (qd_c, qd_g, every `Telemetry` field) and the whole `IngestReport` (its
//! kind and, when accepted, every `Percept` field). An `Option` is a bool `NAME?` followed by
//! the value when present; an enum is its stable snake_case name.
//!
//! Errors name the header byte, or the record index and its body byte (after decompression;
//! for an uncompressed body also the file byte). A change of the layout above changes the
//! version; a change of the list of outputs (a new telemetry field) shows in `verify` as a
//! mismatch naming the first field that differs, and the traces are then regenerated.

//!
//! # File format, version 2
//!
//! (Read by this build; written with `precut record --format 2`.) Everything of version 1 holds, with these additions:
//!
//! - Header: version 2; body compression 2, **chunked**: the body is a sequence of chunks, each
//!   `[raw length u32 (1 … CHUNK_CAP)][packed length u32][CRC-32 (IEEE) of the raw bytes u32]`
//!   followed by one zlib stream of exactly the raw bytes. A chunk holds whole records (cut
//!   after the record that takes it past `CHUNK_TARGET`); the end record is in the last chunk.
//!   A damaged chunk is an error naming its file byte and the record being read.
//! - `P` (0x50), one `adopt_prepared(prepare(frame, centre), t)` call of the real-time loop:
//!   `t`, a centre flag byte (0 none: the frame's own p_c; 1 given), the centre (3 × `f64`,
//!   zero when absent), the frame as in `F`, then the outputs. `verify` replays it through
//!   `FramePreparer::prepare` and `Controller::adopt_prepared`.
//! - `E` (0x45): the counts, then a truncation flag byte; when 1, the first cycle not recorded
//!   (`u64`, equal to the cycle count) and the reason (`u8` length ≤ 255, UTF-8): the recording
//!   ended before the run did (writer behind, frame lost, disk full).

//!
//! # File format, version 3
//!
//! What this build writes; everything of version 2 holds, with one addition: every frame (in
//! `F` and `P` records) starts with an **encoding byte**, 0 or 1, before its common fields
//! (capture time, p_c, p_g, stem range, drop counters, n_S and n_W − n_S, as in version 1).
//!
//! - 0, points: the byte planes of version 1 follow.
//! - 1, **compact**: the decimated depth image that the host built the points from, with its
//!   intrinsics, the believed camera pose, the stem labels and a digest of the points
//!   ([`compact`] has the layout). The reader rebuilds the points with the host's own
//!   reconstruction (`sim::camera::deproject_image`) and checks the counts, drop counters and
//!   digest against the recorded ones: a frame whose reconstruction does not match is an error
//!   naming the record and its byte offset.
//!
//! The recorder stores a frame compactly only after rebuilding it from the image and finding
//! it equal to the frame the core was handed, bit for bit; otherwise, and wherever the host has
//! no depth image (the real-time loop's frames, recordings, RealSense), as points.

pub mod compact;
pub mod fields;
pub mod format;
pub mod record;
pub mod verify;

pub use format::Truncation;
pub use format::{Compression, TraceError};
pub use record::{record, record_with_progress, Inject, NoProbe, Probe, RecordOptions, Recorded};
pub use verify::{open_trace, verify, verify_file, Mismatch, Verified};
