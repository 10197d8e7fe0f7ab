//! Reading and writing the golden-trace file format (described in [`crate::golden`]).
//!
//! The reader never panics and never allocates more than the format's bounds allow, whatever
//! the bytes: every malformed, truncated or unknown-version file is a [`TraceError`] naming the
//! record and the byte offset.

use std::io::{self, BufRead, BufReader, BufWriter, Read, Seek, SeekFrom, Write};

use flate2::bufread::ZlibDecoder;
use flate2::write::ZlibEncoder;
use precut_core::cloud::{Dropped, FRAME_CAP, STEM_CAP};
use precut_core::controller::Measurements;
use precut_core::Vec3;

use super::compact::{self, DepthFrame, FIXED_LEN};
use super::fields::{Value, TEXT_CAP};

/// The first 8 bytes of every trace.
pub const MAGIC: [u8; 8] = *b"PRECUTGT";
/// The format version this build writes (it reads 1 to 3).
pub const VERSION: u32 = 3;
/// The oldest format version this build reads.
pub const VERSION_MIN: u32 = 1;
/// Longest scene name [bytes].
pub const SCENE_CAP: usize = 4096;
/// Longest configuration [bytes].
pub const CONFIG_CAP: usize = 1 << 20;
/// Most output values of one record.
pub const VALUES_CAP: usize = 4096;
/// Largest count of one kind of dropped point a frame record may claim (the replay re-creates
/// each dropped point to reproduce the frame's counters, so the count bounds its work).
pub const DROPPED_CAP: u32 = 1 << 20;
/// Byte offset of the frame and cycle counts in the header (patched when the writer finishes).
const COUNTS_OFFSET: u64 = 16;
/// A chunk of a chunked body is cut after the record that takes its records past this many
/// bytes [bytes] (1 MiB: a few frames, or ~1,000 control cycles; large enough that zlib's
/// 32 KiB window sees enough of a frame's byte planes, small enough that a cut at disk-full
/// loses at most a second of cycles).
pub const CHUNK_TARGET: usize = 1 << 20;
/// Largest uncompressed chunk a reader accepts [bytes]: the target plus one record of a full
/// frame (45,440 points × 24 bytes + its header and outputs), rounded up.
pub const CHUNK_CAP: usize = 4 << 20;
/// Longest reason of a truncated recording [bytes].
pub const REASON_CAP: usize = 255;
/// Version 3: how a frame's points are stored (the byte before its common fields).
const FRAME_POINTS: u8 = 0;
/// Version 3: the frame as its depth image ([`crate::golden::compact`]).
const FRAME_DEPTH: u8 = 1;

/// Record kinds (first byte of a record).
const KIND_INGEST: u8 = b'F';
/// Version 2: `adopt_prepared(prepare(frame, centre), t)` (the real-time loop's split ingest).
const KIND_ADOPT: u8 = b'P';
const KIND_STEP: u8 = b'S';
const KIND_END: u8 = b'E';

/// How the body is stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Compression {
    /// The records as they are.
    None,
    /// One zlib stream (RFC 1950: deflate with an Adler-32 check) of the records, at `level`
    /// 0–9 when writing.
    Zlib(u32),
    /// Version 2: chunks of whole records, each its own zlib stream at `level` with a CRC-32
    /// of its records (so a damaged chunk names its file byte, and a recording cut by a full
    /// disk ends after its last whole chunk).
    Chunked(u32),
}

impl Compression {
    fn code(&self) -> u32 {
        match self {
            Compression::None => 0,
            Compression::Zlib(_) => 1,
            Compression::Chunked(_) => 2,
        }
    }
}

/// Why a recording ended before its run did (version 2 end record).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Truncation {
    /// The first control cycle not recorded.
    pub cycle: u64,
    /// What happened (`writer behind: …`, `disk full: …`).
    pub why: String,
}

/// Everything a trace records once: the run's identity and the controller's construction.
#[derive(Clone, Debug, PartialEq)]
pub struct Header {
    pub compression: Compression,
    /// Ingest records (camera frames handed to the controller).
    pub frames: u64,
    /// Step records (control cycles).
    pub cycles: u64,
    /// The simulator's seed and the simulated duration asked for [s] (information only).
    pub seed: u64,
    pub duration: f64,
    /// The initial ROI center p_r0 given to `Controller::new` [m].
    pub p_r0: [f64; 3],
    /// The scene's name (information only).
    pub scene: String,
    /// The configuration given to `Controller::new`, as JSON that reads back to the same bits.
    pub config: Vec<u8>,
}

/// One frame as the controller received it: header, drop counters, stem points S and the
/// rest W − S, each in push order.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameIn {
    pub t_capture: f64,
    pub p_c: Vec3,
    pub p_g: Vec3,
    pub stem_range: f64,
    pub dropped: Dropped,
    pub stem: Vec<Vec3>,
    pub rest: Vec<Vec3>,
    /// Version 3: what the host built the points from, when the frame is stored compactly
    /// (the points above are then its reconstruction).
    pub depth: Option<DepthFrame>,
}

/// One call of the core with what it returned.
#[derive(Clone, Debug, PartialEq)]
pub enum Record {
    /// `ingest_frame(frame, t)`.
    Ingest {
        t: f64,
        frame: FrameIn,
        outputs: Vec<Value>,
    },
    /// `step(meas, t)`.
    Step {
        t: f64,
        meas: Measurements,
        outputs: Vec<Value>,
    },
    /// Version 2: `adopt_prepared(prepare(frame, centre), t)`; `centre` is the pair index's
    /// centre given to `FramePreparer::prepare` (`None`: the frame's own p_c).
    Adopt {
        t: f64,
        centre: Option<Vec3>,
        frame: FrameIn,
        outputs: Vec<Value>,
    },
    /// The last record: the counts again (a cut file has none), and in version 2 whether the
    /// recording ended early, at which cycle and why.
    End {
        frames: u64,
        cycles: u64,
        truncated: Option<Truncation>,
    },
}

/// What is wrong with a trace file.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    #[error("header byte {offset}: {what}")]
    Header { offset: u64, what: String },
    #[error("record {record} at body byte {offset}{}: {what}", file_offset(*.file))]
    Record {
        /// Index of the record (0-based, ingest and step records counted together).
        record: u64,
        /// Offset in the body after decompression [bytes].
        offset: u64,
        /// Offset in the file, for an uncompressed body.
        file: Option<u64>,
        what: String,
    },
    #[error("{0}")]
    Io(#[from] io::Error),
}

fn file_offset(f: Option<u64>) -> String {
    f.map(|b| format!(" (file byte {b})")).unwrap_or_default()
}

/// The view of one frame that the writer stores (borrowed from a core `Frame` or a
/// [`FrameIn`]).
#[derive(Clone, Copy, Debug)]
pub struct FrameView<'a> {
    pub t_capture: f64,
    pub p_c: Vec3,
    pub p_g: Vec3,
    pub stem_range: f64,
    pub dropped: Dropped,
    pub stem: &'a [Vec3],
    pub rest: &'a [Vec3],
    /// Store the frame as this image (version 3) rather than its points: only when the
    /// image reproduces the points ([`DepthFrame::reproduces`]).
    pub depth: Option<&'a DepthFrame>,
}

impl<'a> FrameView<'a> {
    pub fn of(f: &'a precut_core::cloud::Frame) -> Self {
        FrameView {
            t_capture: f.t_capture(),
            p_c: f.p_c(),
            p_g: f.p_g(),
            stem_range: f.stem_range(),
            dropped: f.dropped(),
            stem: f.stem(),
            rest: f.rest(),
            depth: None,
        }
    }

    /// As [`FrameView::of`], stored as `depth` (checked by the caller).
    pub fn compact(f: &'a precut_core::cloud::Frame, depth: &'a DepthFrame) -> Self {
        FrameView {
            depth: Some(depth),
            ..FrameView::of(f)
        }
    }
}

impl FrameIn {
    pub fn view(&self) -> FrameView<'_> {
        FrameView {
            t_capture: self.t_capture,
            p_c: self.p_c,
            p_g: self.p_g,
            stem_range: self.stem_range,
            dropped: self.dropped,
            stem: &self.stem,
            rest: &self.rest,
            depth: self.depth.as_ref(),
        }
    }
}

/// A file a writer can cut back to a length (to end a recording after its last whole chunk when
/// the disk is full).
pub trait SetLen {
    fn set_len_to(&mut self, len: u64) -> io::Result<()>;
}

impl SetLen for std::fs::File {
    fn set_len_to(&mut self, len: u64) -> io::Result<()> {
        self.set_len(len)
    }
}

impl SetLen for io::Cursor<Vec<u8>> {
    fn set_len_to(&mut self, len: u64) -> io::Result<()> {
        self.get_mut().truncate(len as usize);
        Ok(())
    }
}

/// A chunked body being written: records gather in `raw`; [`ChunkW::cut`] compresses them
/// into one chunk `[raw length u32][packed length u32][CRC-32 of raw u32][packed]`.
struct ChunkW<W: Write> {
    w: W,
    raw: Vec<u8>,
    packed: Vec<u8>,
    level: u32,
    /// File length after the last whole chunk [bytes].
    good_len: u64,
}

impl<W: Write> ChunkW<W> {
    fn cut(&mut self) -> io::Result<()> {
        if self.raw.is_empty() {
            return Ok(());
        }
        self.packed.clear();
        let mut z = ZlibEncoder::new(
            std::mem::take(&mut self.packed),
            flate2::Compression::new(self.level.min(9)),
        );
        z.write_all(&self.raw)?;
        let packed = z.finish()?;
        let mut crc = flate2::Crc::new();
        crc.update(&self.raw);
        let mut head = [0u8; 12];
        head[0..4].copy_from_slice(&(self.raw.len() as u32).to_le_bytes());
        head[4..8].copy_from_slice(&(packed.len() as u32).to_le_bytes());
        head[8..12].copy_from_slice(&crc.sum().to_le_bytes());
        let r = self
            .w
            .write_all(&head)
            .and_then(|_| self.w.write_all(&packed));
        self.packed = packed;
        r?;
        self.good_len += (12 + self.packed.len()) as u64;
        self.raw.clear();
        Ok(())
    }
}

enum BodyW<W: Write> {
    Plain(BufWriter<W>),
    Zlib(ZlibEncoder<BufWriter<W>>),
    Chunked(ChunkW<W>),
}

impl<W: Write> BodyW<W> {
    /// Appends one whole record.
    fn put(&mut self, b: &[u8]) -> io::Result<()> {
        match self {
            BodyW::Plain(w) => w.write_all(b),
            BodyW::Zlib(w) => w.write_all(b),
            BodyW::Chunked(c) => {
                c.raw.extend_from_slice(b);
                if c.raw.len() >= CHUNK_TARGET {
                    c.cut()?;
                }
                Ok(())
            }
        }
    }
}

/// Writes a trace: the header, then one record per call, then [`TraceWriter::finish`].
pub struct TraceWriter<W: Write + Seek> {
    body: BodyW<W>,
    version: u32,
    frames: u64,
    cycles: u64,
    buf: Vec<u8>,
}

fn f64s(buf: &mut Vec<u8>, xs: &[f64]) {
    for x in xs {
        buf.extend_from_slice(&x.to_bits().to_le_bytes());
    }
}

fn vec3(buf: &mut Vec<u8>, v: &Vec3) {
    f64s(buf, &[v.x, v.y, v.z]);
}

fn values(buf: &mut Vec<u8>, vs: &[Value]) -> io::Result<()> {
    let n = u16::try_from(vs.len())
        .ok()
        .filter(|n| usize::from(*n) <= VALUES_CAP)
        .ok_or_else(|| {
            io::Error::other(format!("{} output values (at most {VALUES_CAP})", vs.len()))
        })?;
    buf.extend_from_slice(&n.to_le_bytes());
    for v in vs {
        buf.push(v.kind());
        match v {
            Value::F64(b) | Value::U64(b) => buf.extend_from_slice(&b.to_le_bytes()),
            Value::Bool(b) => buf.push(u8::from(*b)),
            Value::Text(s) => {
                if s.len() > TEXT_CAP {
                    return Err(io::Error::other(format!("text value of {} bytes", s.len())));
                }
                buf.push(s.len() as u8);
                buf.extend_from_slice(s.as_bytes());
            }
        }
    }
    Ok(())
}

/// A frame's fields as the format stores them (after the record's time): in version 3 an
/// encoding byte, then the common fields, then the points or the depth image.
fn frame_bytes(b: &mut Vec<u8>, f: &FrameView<'_>, version: u32) {
    let depth = f.depth.filter(|_| version >= 3);
    if version >= 3 {
        b.push(if depth.is_some() {
            FRAME_DEPTH
        } else {
            FRAME_POINTS
        });
    }
    f64s(b, &[f.t_capture]);
    vec3(b, &f.p_c);
    vec3(b, &f.p_g);
    f64s(b, &[f.stem_range]);
    let d = f.dropped;
    for c in [d.non_finite, d.stem_out_of_range, d.frame_full, d.stem_full] {
        b.extend_from_slice(&c.to_le_bytes());
    }
    b.extend_from_slice(&(f.stem.len() as u32).to_le_bytes());
    b.extend_from_slice(&(f.rest.len() as u32).to_le_bytes());
    if let Some(d) = depth {
        d.encode(compact::digest(f.stem, f.rest, f.dropped), b);
        return;
    }
    // Byte planes: byte k of every coordinate, then byte k + 1, … (the high bytes of
    // neighbouring points are alike, so the planes compress well).
    let n = 3 * (f.stem.len() + f.rest.len());
    let start = b.len();
    b.resize(start + 8 * n, 0);
    for (i, p) in f.stem.iter().chain(f.rest.iter()).enumerate() {
        for (c, x) in [p.x, p.y, p.z].iter().enumerate() {
            for (k, byte) in x.to_bits().to_le_bytes().iter().enumerate() {
                b[start + k * n + 3 * i + c] = *byte;
            }
        }
    }
}

impl<W: Write + Seek> TraceWriter<W> {
    /// Writes `h` in the current version (its counts are replaced by the records written when
    /// finishing).
    pub fn new(w: W, h: &Header) -> io::Result<Self> {
        Self::with_version(w, h, VERSION)
    }

    /// Writes `h` in format `version` (1 or 2; version 1 has no chunked body, no adopt record
    /// and no truncation).
    pub fn with_version(mut w: W, h: &Header, version: u32) -> io::Result<Self> {
        if h.scene.len() > SCENE_CAP || h.config.len() > CONFIG_CAP {
            return Err(io::Error::other("scene name or configuration too long"));
        }
        if !(VERSION_MIN..=VERSION).contains(&version)
            || (version < 2 && matches!(h.compression, Compression::Chunked(_)))
        {
            return Err(io::Error::other(format!(
                "format version {version} cannot store {:?}",
                h.compression
            )));
        }
        let mut b = Vec::with_capacity(96 + h.scene.len() + h.config.len());
        b.extend_from_slice(&MAGIC);
        b.extend_from_slice(&version.to_le_bytes());
        b.extend_from_slice(&h.compression.code().to_le_bytes());
        b.extend_from_slice(&0u64.to_le_bytes());
        b.extend_from_slice(&0u64.to_le_bytes());
        b.extend_from_slice(&h.seed.to_le_bytes());
        f64s(&mut b, &[h.duration]);
        f64s(&mut b, &h.p_r0);
        b.extend_from_slice(&(h.scene.len() as u32).to_le_bytes());
        b.extend_from_slice(h.scene.as_bytes());
        b.extend_from_slice(&(h.config.len() as u32).to_le_bytes());
        b.extend_from_slice(&h.config);
        w.write_all(&b)?;
        let body = match h.compression {
            Compression::None => BodyW::Plain(BufWriter::with_capacity(1 << 16, w)),
            Compression::Zlib(level) => BodyW::Zlib(ZlibEncoder::new(
                BufWriter::with_capacity(1 << 16, w),
                flate2::Compression::new(level.min(9)),
            )),
            Compression::Chunked(level) => BodyW::Chunked(ChunkW {
                w,
                raw: Vec::with_capacity(CHUNK_TARGET + (2 << 20)),
                packed: Vec::with_capacity(CHUNK_TARGET + (2 << 20)),
                level,
                good_len: b.len() as u64,
            }),
        };
        Ok(TraceWriter {
            body,
            version,
            frames: 0,
            cycles: 0,
            buf: Vec::new(),
        })
    }

    /// One `ingest_frame(frame, t)` call and its outputs.
    pub fn ingest(&mut self, t: f64, f: &FrameView<'_>, outputs: &[Value]) -> io::Result<()> {
        let b = &mut self.buf;
        b.clear();
        b.push(KIND_INGEST);
        f64s(b, &[t]);
        frame_bytes(b, f, self.version);
        values(b, outputs)?;
        // Counted first: a failed chunk still holds the record (see `finish_after_error`).
        self.frames += 1;
        self.body.put(&self.buf)
    }

    /// One `adopt_prepared(prepare(frame, centre), t)` call and its outputs (version 2).
    pub fn adopt(
        &mut self,
        t: f64,
        centre: Option<Vec3>,
        f: &FrameView<'_>,
        outputs: &[Value],
    ) -> io::Result<()> {
        if self.version < 2 {
            return Err(io::Error::other("format version 1 has no adopt record"));
        }
        let b = &mut self.buf;
        b.clear();
        b.push(KIND_ADOPT);
        f64s(b, &[t]);
        b.push(u8::from(centre.is_some()));
        vec3(b, &centre.unwrap_or_else(Vec3::zeros));
        frame_bytes(b, f, self.version);
        values(b, outputs)?;
        // Counted first: a failed chunk still holds the record (see `finish_after_error`).
        self.frames += 1;
        self.body.put(&self.buf)
    }

    /// One `step(meas, t)` call and its outputs.
    pub fn step(&mut self, t: f64, m: &Measurements, outputs: &[Value]) -> io::Result<()> {
        let b = &mut self.buf;
        b.clear();
        b.push(KIND_STEP);
        f64s(b, &[t]);
        f64s(b, &m.q_c);
        f64s(b, &m.qd_c);
        f64s(b, &m.q_g);
        f64s(b, &m.qd_g);
        f64s(b, &m.f);
        values(b, outputs)?;
        self.cycles += 1;
        self.body.put(&self.buf)
    }

    /// Writes `r` as it is (an `End` record finishes the file: use [`TraceWriter::finish`]).
    pub fn record(&mut self, r: &Record) -> io::Result<()> {
        match r {
            Record::Ingest { t, frame, outputs } => self.ingest(*t, &frame.view(), outputs),
            Record::Adopt {
                t,
                centre,
                frame,
                outputs,
            } => self.adopt(*t, *centre, &frame.view(), outputs),
            Record::Step { t, meas, outputs } => self.step(*t, meas, outputs),
            Record::End { .. } => Err(io::Error::other("an End record is written by finish")),
        }
    }

    /// Records written so far: (frames, cycles).
    pub fn counts(&self) -> (u64, u64) {
        (self.frames, self.cycles)
    }

    fn end_record(&self, truncated: Option<&Truncation>) -> io::Result<Vec<u8>> {
        let mut end = vec![KIND_END];
        end.extend_from_slice(&self.frames.to_le_bytes());
        end.extend_from_slice(&self.cycles.to_le_bytes());
        if self.version >= 2 {
            match truncated {
                None => end.push(0),
                Some(tr) => {
                    end.push(1);
                    end.extend_from_slice(&tr.cycle.to_le_bytes());
                    let why = truncate_utf8(&tr.why, REASON_CAP);
                    end.push(why.len() as u8);
                    end.extend_from_slice(why.as_bytes());
                }
            }
        } else if truncated.is_some() {
            return Err(io::Error::other(
                "format version 1 cannot say it was truncated",
            ));
        }
        Ok(end)
    }

    /// Writes the end record, completes the body and patches the header's counts.
    pub fn finish(self) -> io::Result<W> {
        self.finish_with(None)
    }

    /// As [`TraceWriter::finish`], with the end record saying whether (and why) the recording
    /// stopped before the run did (version 2).
    pub fn finish_with(mut self, truncated: Option<&Truncation>) -> io::Result<W> {
        let end = self.end_record(truncated)?;
        self.body.put(&end)?;
        let mut w = match self.body {
            BodyW::Plain(w) => w.into_inner().map_err(|e| e.into_error())?,
            BodyW::Zlib(z) => z.finish()?.into_inner().map_err(|e| e.into_error())?,
            BodyW::Chunked(mut c) => {
                c.cut()?;
                c.w
            }
        };
        patch_counts(&mut w, self.frames, self.cycles)?;
        Ok(w)
    }
}

fn patch_counts<W: Write + Seek>(w: &mut W, frames: u64, cycles: u64) -> io::Result<()> {
    w.seek(SeekFrom::Start(COUNTS_OFFSET))?;
    w.write_all(&frames.to_le_bytes())?;
    w.write_all(&cycles.to_le_bytes())?;
    w.seek(SeekFrom::End(0))?;
    w.flush()
}

impl<W: Write + Seek + SetLen> TraceWriter<W> {
    /// Ends a chunked recording after a write error (a full disk): cuts the file back to its
    /// last whole chunk, drops the records that were not in it, and writes the end record with
    /// `truncated`, whose cycle is then the first cycle not in the file. The records of the
    /// lost chunk are gone; the file stays a valid trace of what came before.
    pub fn finish_after_error(self, why: &str) -> io::Result<(W, Truncation)> {
        let BodyW::Chunked(mut c) = self.body else {
            return Err(io::Error::other(
                "only a chunked body can be ended after a write error",
            ));
        };
        // Count what the last whole chunk holds: re-read nothing, count the records dropped.
        let dropped = RecordCounts::of(&c.raw, self.version);
        let frames = self.frames - dropped.frames.min(self.frames);
        let cycles = self.cycles - dropped.cycles.min(self.cycles);
        let tr = Truncation {
            cycle: cycles,
            why: why.to_string(),
        };
        c.raw.clear();
        c.w.set_len_to(c.good_len)?;
        c.w.seek(SeekFrom::Start(c.good_len))?;
        let mut end = vec![KIND_END];
        end.extend_from_slice(&frames.to_le_bytes());
        end.extend_from_slice(&cycles.to_le_bytes());
        end.push(1);
        end.extend_from_slice(&tr.cycle.to_le_bytes());
        let w8 = truncate_utf8(&tr.why, REASON_CAP);
        end.push(w8.len() as u8);
        end.extend_from_slice(w8.as_bytes());
        c.raw.extend_from_slice(&end);
        c.cut()?;
        let mut w = c.w;
        patch_counts(&mut w, frames, cycles)?;
        Ok((w, tr))
    }
}

/// The frame and step records in a run of whole records written by this writer (parsed by
/// their kinds and lengths; only used on the writer's own bytes).
struct RecordCounts {
    frames: u64,
    cycles: u64,
}

impl RecordCounts {
    fn of(raw: &[u8], version: u32) -> RecordCounts {
        let mut r = TraceBody::new(raw, version);
        let (mut frames, mut cycles) = (0, 0);
        while let Some(k) = r.skip_record() {
            match k {
                KIND_STEP => cycles += 1,
                KIND_INGEST | KIND_ADOPT => frames += 1,
                _ => break,
            }
        }
        RecordCounts { frames, cycles }
    }
}

/// Walks whole records of a body in memory without decoding their values.
struct TraceBody<'a> {
    b: &'a [u8],
    at: usize,
    version: u32,
}

impl<'a> TraceBody<'a> {
    fn new(b: &'a [u8], version: u32) -> Self {
        TraceBody { b, at: 0, version }
    }
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let s = self.b.get(self.at..self.at.checked_add(n)?)?;
        self.at += n;
        Some(s)
    }
    fn u32(&mut self) -> Option<usize> {
        let s = self.take(4)?;
        Some(u32::from_le_bytes([s[0], s[1], s[2], s[3]]) as usize)
    }
    fn frame(&mut self) -> Option<()> {
        let enc = if self.version >= 3 {
            self.take(1)?[0]
        } else {
            FRAME_POINTS
        };
        self.take(8 * 8 + 16)?;
        let n = self.u32()? + self.u32()?;
        if enc == FRAME_DEPTH {
            let fixed = self.take(FIXED_LEN)?;
            let w = usize::from(u16::from_le_bytes([fixed[9], fixed[10]]));
            let h = usize::from(u16::from_le_bytes([fixed[11], fixed[12]]));
            let mask = self.take((w * h).div_ceil(8))?;
            let n_valid = compact::valid_pixels(mask, w * h);
            self.take(n_valid.div_ceil(8) + 4 * n_valid)?;
        } else {
            self.take(24 * n)?;
        }
        Some(())
    }
    fn values(&mut self) -> Option<()> {
        let s = self.take(2)?;
        for _ in 0..u16::from_le_bytes([s[0], s[1]]) {
            match self.take(1)?[0] {
                1 | 2 => self.take(8)?,
                3 => self.take(1)?,
                _ => {
                    let n = usize::from(self.take(1)?[0]);
                    self.take(n)?
                }
            };
        }
        Some(())
    }
    /// The kind of the record skipped, `None` at the end.
    fn skip_record(&mut self) -> Option<u8> {
        let k = self.take(1)?[0];
        match k {
            KIND_STEP => {
                self.take(28 * 8)?;
            }
            KIND_INGEST => {
                self.take(8)?;
                self.frame()?;
            }
            KIND_ADOPT => {
                self.take(8 + 1 + 24)?;
                self.frame()?;
            }
            _ => return None,
        }
        self.values()?;
        Some(k)
    }
}

/// The longest prefix of `s` of at most `n` bytes that ends on a character boundary.
fn truncate_utf8(s: &str, n: usize) -> &str {
    let mut k = s.len().min(n);
    while !s.is_char_boundary(k) {
        k -= 1;
    }
    &s[..k]
}

/// Counts the bytes read through it.
struct Counted<R> {
    inner: R,
    n: u64,
}

impl<R: Read> Read for Counted<R> {
    fn read(&mut self, b: &mut [u8]) -> io::Result<usize> {
        let k = self.inner.read(b)?;
        self.n += k as u64;
        Ok(k)
    }
}

/// Reads a chunked body: each chunk's zlib stream is inflated whole and checked against its
/// CRC-32 before any of its bytes are handed on; a clean end of file is only allowed between
/// chunks.
struct ChunkR<R: BufRead> {
    inner: R,
    /// File offset of the next chunk [bytes].
    file: u64,
    /// File offset of the chunk being read.
    chunk_at: u64,
    raw: Vec<u8>,
    pos: usize,
    packed: Vec<u8>,
}

impl<R: BufRead> ChunkR<R> {
    fn bad(&self, what: String) -> io::Error {
        io::Error::new(
            io::ErrorKind::InvalidData,
            format!("chunk at file byte {}: {what}", self.chunk_at),
        )
    }

    /// Reads the next chunk; `Ok(false)` at a clean end of file.
    fn next_chunk(&mut self) -> io::Result<bool> {
        self.chunk_at = self.file;
        if self.inner.fill_buf()?.is_empty() {
            return Ok(false);
        }
        let mut head = [0u8; 12];
        self.inner.read_exact(&mut head).map_err(|e| {
            if e.kind() == io::ErrorKind::UnexpectedEof {
                self.bad("truncated inside the chunk header".into())
            } else {
                e
            }
        })?;
        let word = |i: usize| u32::from_le_bytes([head[i], head[i + 1], head[i + 2], head[i + 3]]);
        let (n_raw, n_packed, crc) = (word(0) as usize, word(4) as usize, word(8));
        if n_raw == 0 || n_raw > CHUNK_CAP {
            return Err(self.bad(format!("{n_raw} uncompressed bytes (1 to {CHUNK_CAP})")));
        }
        // zlib never grows data by more than ~0.03 % plus a few bytes.
        if n_packed == 0 || n_packed > n_raw + n_raw / 256 + 64 {
            return Err(self.bad(format!(
                "{n_packed} compressed bytes for {n_raw} uncompressed"
            )));
        }
        self.packed.resize(n_packed, 0);
        self.inner.read_exact(&mut self.packed).map_err(|e| {
            if e.kind() == io::ErrorKind::UnexpectedEof {
                self.bad(format!(
                    "truncated: the file ends inside its {n_packed} compressed bytes"
                ))
            } else {
                e
            }
        })?;
        self.file += 12 + n_packed as u64;
        self.raw.clear();
        self.raw.reserve(n_raw);
        let mut z = flate2::bufread::ZlibDecoder::new(&self.packed[..]);
        // At most n_raw + 1 bytes, so a forged stream cannot inflate without bound.
        let got = (&mut z)
            .take(n_raw as u64 + 1)
            .read_to_end(&mut self.raw)
            .map_err(|e| self.bad(format!("zlib: {e}")))?;
        if got != n_raw {
            return Err(self.bad(format!(
                "inflates to {got}{} bytes, its header says {n_raw}",
                if got > n_raw { "+" } else { "" }
            )));
        }
        if z.total_in() != n_packed as u64 {
            return Err(self.bad(format!(
                "{} bytes after its zlib stream",
                n_packed as u64 - z.total_in()
            )));
        }
        let mut c = flate2::Crc::new();
        c.update(&self.raw);
        if c.sum() != crc {
            return Err(self.bad(format!(
                "CRC-32 0x{:08x} of its {n_raw} bytes, its header says 0x{crc:08x} (damaged)",
                c.sum()
            )));
        }
        self.pos = 0;
        Ok(true)
    }
}

impl<R: BufRead> Read for ChunkR<R> {
    fn read(&mut self, b: &mut [u8]) -> io::Result<usize> {
        if b.is_empty() {
            return Ok(0);
        }
        if self.pos == self.raw.len() && !self.next_chunk()? {
            return Ok(0);
        }
        let n = b.len().min(self.raw.len() - self.pos);
        b[..n].copy_from_slice(&self.raw[self.pos..self.pos + n]);
        self.pos += n;
        Ok(n)
    }
}

enum BodyR<R: Read> {
    Plain(Counted<BufReader<R>>),
    Zlib(Counted<ZlibDecoder<BufReader<R>>>),
    Chunked(Counted<ChunkR<BufReader<R>>>),
}

/// Reads a trace record by record.
pub struct TraceReader<R: Read> {
    header: Header,
    /// The file's format version (1 or 2).
    version: u32,
    header_len: u64,
    body: BodyR<R>,
    /// Records read so far (ingest and step) and of each kind.
    records: u64,
    frames: u64,
    cycles: u64,
    ended: bool,
    /// Offset of the record being read.
    at: u64,
    /// Version 3: the frame that compact frames are rebuilt into (made at the first one).
    scratch: Option<Box<precut_core::cloud::Frame>>,
    /// Version 3: frames read that were stored as their depth image.
    compact_frames: u64,
}

/// Reads exactly `N` bytes of the header.
struct HeaderBytes<'r, R: Read> {
    r: &'r mut R,
    off: u64,
}

impl<R: Read> HeaderBytes<'_, R> {
    fn take(&mut self, n: usize, what: &str) -> Result<Vec<u8>, TraceError> {
        let mut v = vec![0u8; n];
        self.r.read_exact(&mut v).map_err(|e| TraceError::Header {
            offset: self.off,
            what: if e.kind() == io::ErrorKind::UnexpectedEof {
                format!("file ends inside the header ({what})")
            } else {
                format!("cannot read the {what}: {e}")
            },
        })?;
        self.off += n as u64;
        Ok(v)
    }
    fn u32(&mut self, what: &str) -> Result<u32, TraceError> {
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self, what: &str) -> Result<u64, TraceError> {
        let b = self.take(8, what)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(&b);
        Ok(u64::from_le_bytes(a))
    }
    fn f64(&mut self, what: &str) -> Result<f64, TraceError> {
        Ok(f64::from_bits(self.u64(what)?))
    }
    fn err(&self, at: u64, what: String) -> TraceError {
        TraceError::Header { offset: at, what }
    }
}

impl<R: Read> TraceReader<R> {
    /// Reads and checks the header.
    pub fn new(mut r: R) -> Result<Self, TraceError> {
        let mut h = HeaderBytes { r: &mut r, off: 0 };
        let magic = h.take(8, "magic")?;
        if magic != MAGIC {
            return Err(h.err(
                0,
                format!(
                    "not a precut golden trace (magic {:?}, expected \"PRECUTGT\")",
                    String::from_utf8_lossy(&magic)
                ),
            ));
        }
        let version = h.u32("version")?;
        if !(VERSION_MIN..=VERSION).contains(&version) {
            return Err(h.err(
                8,
                format!(
                    "unknown format version {version} (this build reads versions \
                     {VERSION_MIN} to {VERSION})"
                ),
            ));
        }
        let compression = match h.u32("compression")? {
            0 => Compression::None,
            1 => Compression::Zlib(6),
            2 if version >= 2 => Compression::Chunked(6),
            c => {
                return Err(h.err(
                    12,
                    format!(
                        "unknown compression {c} (version {version}: 0 none, 1 zlib{})",
                        if version >= 2 { ", 2 chunked" } else { "" }
                    ),
                ))
            }
        };
        let frames = h.u64("frame count")?;
        let cycles = h.u64("cycle count")?;
        let seed = h.u64("seed")?;
        let duration = h.f64("duration")?;
        let p_r0 = [h.f64("p_r0")?, h.f64("p_r0")?, h.f64("p_r0")?];
        let at = h.off;
        let n = h.u32("scene name length")? as usize;
        if n > SCENE_CAP {
            return Err(h.err(at, format!("scene name of {n} bytes (at most {SCENE_CAP})")));
        }
        let scene = String::from_utf8(h.take(n, "scene name")?)
            .map_err(|_| h.err(at + 4, "scene name is not UTF-8".into()))?;
        let at = h.off;
        let n = h.u32("configuration length")? as usize;
        if n > CONFIG_CAP {
            return Err(h.err(
                at,
                format!("configuration of {n} bytes (at most {CONFIG_CAP})"),
            ));
        }
        let config = h.take(n, "configuration")?;
        let header_len = h.off;
        let inner = BufReader::with_capacity(1 << 16, r);
        let body = match compression {
            Compression::None => BodyR::Plain(Counted { inner, n: 0 }),
            Compression::Zlib(_) => BodyR::Zlib(Counted {
                inner: ZlibDecoder::new(inner),
                n: 0,
            }),
            Compression::Chunked(_) => BodyR::Chunked(Counted {
                inner: ChunkR {
                    inner,
                    file: header_len,
                    chunk_at: header_len,
                    raw: Vec::new(),
                    pos: 0,
                    packed: Vec::new(),
                },
                n: 0,
            }),
        };
        Ok(TraceReader {
            header: Header {
                compression,
                frames,
                cycles,
                seed,
                duration,
                p_r0,
                scene,
                config,
            },
            version,
            header_len,
            body,
            records: 0,
            frames: 0,
            cycles: 0,
            ended: false,
            at: 0,
            scratch: None,
            compact_frames: 0,
        })
    }

    /// Frames read so far that were stored as their depth image (version 3).
    pub fn compact_frames(&self) -> u64 {
        self.compact_frames
    }

    pub fn header(&self) -> &Header {
        &self.header
    }

    /// The file's format version.
    pub fn version(&self) -> u32 {
        self.version
    }

    /// An error about the record read last (e.g. a frame that cannot be rebuilt).
    pub fn record_error(&self, what: String) -> TraceError {
        TraceError::Record {
            record: self.records.saturating_sub(1),
            offset: self.at,
            file: self.file_offset(self.at),
            what,
        }
    }

    /// Offset of the configuration in the file (for an error about it).
    pub fn config_offset(&self) -> u64 {
        self.header_len - self.header.config.len() as u64
    }

    fn file_offset(&self, body: u64) -> Option<u64> {
        match self.header.compression {
            Compression::None => Some(self.header_len + body),
            Compression::Zlib(_) | Compression::Chunked(_) => None,
        }
    }

    /// Length of the header [bytes] (the body starts there).
    pub fn header_len(&self) -> u64 {
        self.header_len
    }

    fn offset(&self) -> u64 {
        match &self.body {
            BodyR::Plain(c) => c.n,
            BodyR::Zlib(c) => c.n,
            BodyR::Chunked(c) => c.n,
        }
    }

    fn err(&self, what: String) -> TraceError {
        TraceError::Record {
            record: self.records,
            offset: self.at,
            file: self.file_offset(self.at),
            what,
        }
    }

    fn fill(&mut self, b: &mut [u8], what: &str) -> Result<(), TraceError> {
        let r = match &mut self.body {
            BodyR::Plain(c) => c.read_exact(b),
            BodyR::Zlib(c) => c.read_exact(b),
            BodyR::Chunked(c) => c.read_exact(b),
        };
        r.map_err(|e| {
            let off = self.offset();
            self.err(if e.kind() == io::ErrorKind::UnexpectedEof {
                format!("truncated: the body ends inside the {what} (body byte {off})")
            } else {
                format!("cannot read the {what}: {e} (body byte {off})")
            })
        })
    }

    fn u8(&mut self, what: &str) -> Result<u8, TraceError> {
        let mut b = [0u8; 1];
        self.fill(&mut b, what)?;
        Ok(b[0])
    }
    fn u32(&mut self, what: &str) -> Result<u32, TraceError> {
        let mut b = [0u8; 4];
        self.fill(&mut b, what)?;
        Ok(u32::from_le_bytes(b))
    }
    fn u64(&mut self, what: &str) -> Result<u64, TraceError> {
        let mut b = [0u8; 8];
        self.fill(&mut b, what)?;
        Ok(u64::from_le_bytes(b))
    }
    fn f64(&mut self, what: &str) -> Result<f64, TraceError> {
        Ok(f64::from_bits(self.u64(what)?))
    }
    fn arr<const N: usize>(&mut self, what: &str) -> Result<[f64; N], TraceError> {
        let mut a = [0.0; N];
        for x in &mut a {
            *x = self.f64(what)?;
        }
        Ok(a)
    }
    fn vec3(&mut self, what: &str) -> Result<Vec3, TraceError> {
        let [x, y, z] = self.arr::<3>(what)?;
        Ok(Vec3::new(x, y, z))
    }

    fn values(&mut self) -> Result<Vec<Value>, TraceError> {
        let mut b = [0u8; 2];
        self.fill(&mut b, "output count")?;
        let n = usize::from(u16::from_le_bytes(b));
        if n > VALUES_CAP {
            return Err(self.err(format!("{n} output values (at most {VALUES_CAP})")));
        }
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let v = match self.u8("output type")? {
                1 => Value::F64(self.u64("f64 output")?),
                2 => Value::U64(self.u64("integer output")?),
                3 => match self.u8("bool output")? {
                    0 => Value::Bool(false),
                    1 => Value::Bool(true),
                    b => return Err(self.err(format!("output {i}: bool byte {b}"))),
                },
                4 => {
                    let len = usize::from(self.u8("text length")?);
                    let mut s = vec![0u8; len];
                    self.fill(&mut s, "text output")?;
                    Value::Text(
                        String::from_utf8(s)
                            .map_err(|_| self.err(format!("output {i}: text is not UTF-8")))?,
                    )
                }
                k => return Err(self.err(format!("output {i}: unknown value type {k}"))),
            };
            out.push(v);
        }
        Ok(out)
    }

    fn frame(&mut self) -> Result<FrameIn, TraceError> {
        let enc = if self.version >= 3 {
            match self.u8("frame encoding")? {
                b @ (FRAME_POINTS | FRAME_DEPTH) => b,
                b => return Err(self.err(format!("frame encoding {b} (0 points, 1 depth image)"))),
            }
        } else {
            FRAME_POINTS
        };
        let t_capture = self.f64("capture time")?;
        let p_c = self.vec3("p_c")?;
        let p_g = self.vec3("p_g")?;
        let stem_range = self.f64("stem range")?;
        let mut c = [0u32; 4];
        for x in &mut c {
            *x = self.u32("drop counter")?;
            if *x > DROPPED_CAP {
                return Err(self.err(format!(
                    "drop counter {x} above the bound {DROPPED_CAP} this reader rebuilds"
                )));
            }
        }
        let dropped = Dropped {
            non_finite: c[0],
            stem_out_of_range: c[1],
            frame_full: c[2],
            stem_full: c[3],
        };
        let n_s = self.u32("stem point count")? as usize;
        let n_r = self.u32("point count")? as usize;
        if n_s > STEM_CAP || n_s + n_r > FRAME_CAP {
            return Err(self.err(format!(
                "{n_s} stem + {n_r} other points (at most {STEM_CAP} stem, {FRAME_CAP} in all)"
            )));
        }
        if enc == FRAME_DEPTH {
            return self.depth_frame(t_capture, p_c, p_g, stem_range, dropped, n_s, n_r);
        }
        let n = 3 * (n_s + n_r);
        let mut planes = vec![0u8; 8 * n];
        self.fill(&mut planes, "points")?;
        let coord = |i: usize| {
            let mut a = [0u8; 8];
            for (k, byte) in a.iter_mut().enumerate() {
                *byte = planes[k * n + i];
            }
            f64::from_bits(u64::from_le_bytes(a))
        };
        let pts: Vec<Vec3> = (0..n_s + n_r)
            .map(|i| Vec3::new(coord(3 * i), coord(3 * i + 1), coord(3 * i + 2)))
            .collect();
        let rest = pts[n_s..].to_vec();
        let mut stem = pts;
        stem.truncate(n_s);
        Ok(FrameIn {
            t_capture,
            p_c,
            p_g,
            stem_range,
            dropped,
            stem,
            rest,
            depth: None,
        })
    }

    /// A compact frame after its common fields: the image, rebuilt into points and checked
    /// against the recorded counts and digest (a mismatch is an error naming the record).
    #[allow(clippy::too_many_arguments)]
    fn depth_frame(
        &mut self,
        t_capture: f64,
        p_c: Vec3,
        p_g: Vec3,
        stem_range: f64,
        dropped: Dropped,
        n_s: usize,
        n_r: usize,
    ) -> Result<FrameIn, TraceError> {
        let mut fixed = [0u8; FIXED_LEN];
        self.fill(&mut fixed, "depth image header")?;
        let fx =
            compact::Fixed::parse(&fixed).map_err(|e| self.err(format!("depth image: {e}")))?;
        let mut mask = vec![0u8; fx.mask_len()];
        self.fill(&mut mask, "depth image validity bits")?;
        let n = compact::valid_pixels(&mask, fx.width * fx.height);
        let mut rest = vec![0u8; n.div_ceil(8) + 4 * n];
        self.fill(&mut rest, "depth image pixels")?;
        let depth = fx
            .decode(&mask, &rest)
            .map_err(|e| self.err(format!("depth image: {e}")))?;
        let f = self
            .scratch
            .get_or_insert_with(|| Box::new(precut_core::cloud::Frame::new()));
        let rebuilt = depth.rebuild(t_capture, p_c, p_g, stem_range, f);
        let got = (
            f.stem().len(),
            f.rest().len(),
            f.dropped(),
            compact::digest(f.stem(), f.rest(), f.dropped()),
        );
        let (stem, rest) = (f.stem().to_vec(), f.rest().to_vec());
        rebuilt.map_err(|e| self.err(format!("depth image: {e}")))?;
        if got != (n_s, n_r, dropped, fx.digest) {
            return Err(self.err(format!(
                "the depth image's reconstruction does not match the recorded frame: \
                 {} stem + {} other points, drops {:?}, digest 0x{:016x}; recorded {n_s} + \
                 {n_r}, {dropped:?}, 0x{:016x}",
                got.0, got.1, got.2, got.3, fx.digest
            )));
        }
        self.compact_frames += 1;
        Ok(FrameIn {
            t_capture,
            p_c,
            p_g,
            stem_range,
            dropped,
            stem,
            rest,
            depth: Some(depth),
        })
    }

    /// The next record; `Ok(None)` after the end record (and only if nothing follows it).
    pub fn next_record(&mut self) -> Result<Option<Record>, TraceError> {
        if self.ended {
            return Ok(None);
        }
        self.at = self.offset();
        let mut kind = [0u8; 1];
        let got = match &mut self.body {
            BodyR::Plain(c) => c.read(&mut kind),
            BodyR::Zlib(c) => c.read(&mut kind),
            BodyR::Chunked(c) => c.read(&mut kind),
        };
        match got {
            Ok(0) => return Err(self.err("truncated: no end record".into())),
            Ok(_) => {}
            Err(e) => return Err(self.err(format!("cannot read the record kind: {e}"))),
        }
        let r = match kind[0] {
            KIND_INGEST => {
                let t = self.f64("time")?;
                let frame = self.frame()?;
                let outputs = self.values()?;
                self.frames += 1;
                Record::Ingest { t, frame, outputs }
            }
            KIND_ADOPT if self.version >= 2 => {
                let t = self.f64("time")?;
                let centre = match self.u8("centre flag")? {
                    0 => None,
                    1 => Some(()),
                    b => return Err(self.err(format!("centre flag byte {b}"))),
                };
                let c = self.vec3("centre")?;
                let centre = centre.map(|_| c);
                let frame = self.frame()?;
                let outputs = self.values()?;
                self.frames += 1;
                Record::Adopt {
                    t,
                    centre,
                    frame,
                    outputs,
                }
            }
            KIND_STEP => {
                let t = self.f64("time")?;
                let meas = Measurements {
                    q_c: self.arr("q_c")?,
                    qd_c: self.arr("qd_c")?,
                    q_g: self.arr("q_g")?,
                    qd_g: self.arr("qd_g")?,
                    f: self.arr("f")?,
                };
                let outputs = self.values()?;
                self.cycles += 1;
                Record::Step { t, meas, outputs }
            }
            KIND_END => {
                let frames = self.u64("end frame count")?;
                let cycles = self.u64("end cycle count")?;
                let truncated = if self.version >= 2 {
                    match self.u8("truncation flag")? {
                        0 => None,
                        1 => {
                            let cycle = self.u64("truncation cycle")?;
                            let n = usize::from(self.u8("truncation reason length")?);
                            let mut b = vec![0u8; n];
                            self.fill(&mut b, "truncation reason")?;
                            let why = String::from_utf8(b).map_err(|_| {
                                self.err("the truncation reason is not UTF-8".into())
                            })?;
                            if cycle != cycles {
                                return Err(self.err(format!(
                                    "truncated at cycle {cycle} after {cycles} recorded cycles"
                                )));
                            }
                            Some(Truncation { cycle, why })
                        }
                        b => return Err(self.err(format!("truncation flag byte {b}"))),
                    }
                } else {
                    None
                };
                let (hf, hc) = (self.header.frames, self.header.cycles);
                if (frames, cycles) != (hf, hc) || (frames, cycles) != (self.frames, self.cycles) {
                    return Err(self.err(format!(
                        "counts disagree: end record {frames} frames / {cycles} cycles, \
                         header {hf} / {hc}, records read {} / {}",
                        self.frames, self.cycles
                    )));
                }
                self.check_eof()?;
                self.ended = true;
                return Ok(Some(Record::End {
                    frames,
                    cycles,
                    truncated,
                }));
            }
            k => return Err(self.err(format!("unknown record kind 0x{k:02x}"))),
        };
        self.records += 1;
        Ok(Some(r))
    }

    /// Nothing may follow the end record (in the body, nor after a compressed body).
    fn check_eof(&mut self) -> Result<(), TraceError> {
        let mut b = [0u8; 1];
        let (body, file) = match &mut self.body {
            BodyR::Plain(c) => (c.read(&mut b), Ok(0)),
            BodyR::Zlib(c) => {
                let body = c.read(&mut b);
                let rest = c.inner.get_mut().fill_buf().map(|r| r.len());
                (body, rest)
            }
            BodyR::Chunked(c) => (c.read(&mut b), Ok(0)),
        };
        match (body, file) {
            (Ok(0), Ok(0)) => Ok(()),
            (Ok(0), Ok(_)) => Err(self.err("bytes after the compressed body".into())),
            (Ok(0), Err(e)) | (Err(e), _) => Err(self.err(format!("after the end record: {e}"))),
            (Ok(_), _) => Err(self.err("bytes after the end record".into())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Cursor;

    pub(crate) fn sample_header(c: Compression) -> Header {
        Header {
            compression: c,
            frames: 0,
            cycles: 0,
            seed: 7,
            duration: 0.25,
            p_r0: [0.6, -0.0, 0.42],
            scene: "unit".into(),
            config: b"{\"x\": 1}".to_vec(),
        }
    }

    fn sample_frame() -> FrameIn {
        FrameIn {
            t_capture: 1.0 / 30.0,
            p_c: Vec3::new(0.1, 0.2, 0.3),
            p_g: Vec3::new(-0.1, f64::MIN_POSITIVE, 1e300),
            stem_range: 0.7,
            dropped: Dropped {
                non_finite: 3,
                stem_out_of_range: 1,
                frame_full: 0,
                stem_full: 0,
            },
            stem: vec![Vec3::new(0.5, 0.0, 0.4), Vec3::new(0.5, 0.0, 0.41)],
            rest: (0..50)
                .map(|i| Vec3::new(0.01 * i as f64, -0.0, 1.0 / (i + 1) as f64))
                .collect(),
            depth: None,
        }
    }

    pub(crate) fn sample_records() -> Vec<Record> {
        let outputs = vec![
            Value::F64((-0.0f64).to_bits()),
            Value::F64(f64::NAN.to_bits() | 5),
            Value::U64(u64::MAX),
            Value::Bool(true),
            Value::Text("bimanual".into()),
            Value::Text(String::new()),
        ];
        let meas = Measurements {
            q_c: [0.1, -1.2, 1.3, f64::EPSILON, 5e-324, -3.0],
            f: [0.0, 1.0, f64::INFINITY],
            ..Default::default()
        };
        vec![
            Record::Step {
                t: 0.0,
                meas,
                outputs: outputs.clone(),
            },
            Record::Ingest {
                t: 0.034,
                frame: sample_frame(),
                outputs: vec![Value::Text("accepted".into())],
            },
            Record::Step {
                t: 0.036,
                meas,
                outputs,
            },
        ]
    }

    pub(crate) fn write_bytes(c: Compression, records: &[Record]) -> Vec<u8> {
        let mut w = TraceWriter::new(Cursor::new(Vec::new()), &sample_header(c)).unwrap();
        for r in records {
            w.record(r).unwrap();
        }
        w.finish().unwrap().into_inner()
    }

    pub(crate) fn read_all(bytes: &[u8]) -> Result<(Header, Vec<Record>), TraceError> {
        let mut r = TraceReader::new(bytes)?;
        let mut out = Vec::new();
        while let Some(rec) = r.next_record()? {
            out.push(rec);
        }
        Ok((r.header().clone(), out))
    }

    #[test]
    fn records_round_trip_bit_for_bit() {
        for c in [
            Compression::None,
            Compression::Zlib(6),
            Compression::Zlib(1),
            Compression::Chunked(6),
        ] {
            let recs = sample_records();
            let bytes = write_bytes(c, &recs);
            let (h, got) = read_all(&bytes).unwrap();
            assert_eq!(h.frames, 1);
            assert_eq!(h.cycles, 2);
            assert_eq!(h.p_r0[1].to_bits(), (-0.0f64).to_bits());
            assert_eq!(h.scene, "unit");
            assert_eq!(got.len(), 4);
            assert_eq!(
                got[3],
                Record::End {
                    frames: 1,
                    cycles: 2,
                    truncated: None,
                }
            );
            // Bitwise: compare the encodings of the measurements and points.
            for (a, b) in recs.iter().zip(&got) {
                match (a, b) {
                    (
                        Record::Step { t, meas, outputs },
                        Record::Step {
                            t: t2,
                            meas: m2,
                            outputs: o2,
                        },
                    ) => {
                        assert_eq!(t.to_bits(), t2.to_bits());
                        let bits = |m: &Measurements| {
                            m.q_c
                                .iter()
                                .chain(&m.qd_c)
                                .chain(&m.q_g)
                                .chain(&m.qd_g)
                                .chain(&m.f)
                                .map(|x| x.to_bits())
                                .collect::<Vec<_>>()
                        };
                        assert_eq!(bits(meas), bits(m2));
                        assert_eq!(outputs, o2);
                    }
                    (Record::Ingest { frame, .. }, Record::Ingest { frame: f2, .. }) => {
                        let bits = |v: &[Vec3]| {
                            v.iter()
                                .flat_map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
                                .collect::<Vec<_>>()
                        };
                        assert_eq!(bits(&frame.stem), bits(&f2.stem));
                        assert_eq!(bits(&frame.rest), bits(&f2.rest));
                        assert_eq!(frame.dropped, f2.dropped);
                        assert_eq!(frame.p_g.y.to_bits(), f2.p_g.y.to_bits());
                    }
                    _ => panic!("kinds differ: {a:?} vs {b:?}"),
                }
            }
        }
    }

    #[test]
    fn bad_files_are_named_errors() {
        let good = write_bytes(Compression::None, &sample_records());
        let err = |b: &[u8]| read_all(b).unwrap_err().to_string();
        assert!(err(b"").contains("header byte 0"), "{}", err(b""));
        assert!(err(b"GARBAGE!xxxx").contains("not a precut golden trace"));
        let mut v = good.clone();
        v[8] = 4;
        assert_eq!(
            err(&v),
            "header byte 8: unknown format version 4 (this build reads versions 1 to 3)"
        );
        let mut v = good.clone();
        v[12] = 9;
        assert!(err(&v).contains("header byte 12: unknown compression 9"));
        // Cut inside the first step record: record 0, its body offset and file offset.
        let r = TraceReader::new(&good[..]).unwrap();
        let hl = r.header_len() as usize;
        let e = err(&good[..hl + 20]);
        assert!(
            e.starts_with(&format!(
                "record 0 at body byte 0 (file byte {hl}): truncated"
            )),
            "{e}"
        );
        // Cut before the end record.
        let e = err(&good[..good.len() - 18]);
        assert!(e.contains("record 3") && e.contains("no end record"), "{e}");
        // Unknown record kind at the second record.
        let step_len = 1 + 8 + 27 * 8 + 2 + 9 + 9 + 9 + 2 + 10 + 2;
        let mut v = good.clone();
        v[hl + step_len] = b'Q';
        let e = err(&v);
        assert!(
            e.starts_with(&format!("record 1 at body byte {step_len}")),
            "{e}"
        );
        assert!(e.contains("unknown record kind 0x51"), "{e}");
        // Trailing bytes.
        let mut v = good.clone();
        v.push(0);
        assert!(err(&v).contains("bytes after the end record"));
        let mut v = write_bytes(Compression::Zlib(6), &sample_records());
        v.push(0);
        assert!(err(&v).contains("bytes after the compressed body"));
        // Counts forged in the header.
        let mut v = good.clone();
        v[16] = 5;
        assert!(err(&v).contains("counts disagree"));
        // A compressed body cut short.
        let v = write_bytes(Compression::Zlib(6), &sample_records());
        let e = err(&v[..v.len() - 8]);
        assert!(e.starts_with("record "), "{e}");
    }

    /// Version 2's adopt record and truncated end round-trip; version 1 files still read.
    #[test]
    fn adopt_records_truncation_and_version_1() {
        let mut recs = sample_records();
        let frame = sample_frame();
        recs.push(Record::Adopt {
            t: 0.07,
            centre: Some(Vec3::new(0.5, -0.0, 0.25)),
            frame: frame.clone(),
            outputs: vec![Value::Text("stale".into())],
        });
        recs.push(Record::Adopt {
            t: 0.08,
            centre: None,
            frame,
            outputs: vec![],
        });
        let tr = Truncation {
            cycle: 2,
            why: "writer behind: ✓".into(),
        };
        for c in [Compression::None, Compression::Chunked(1)] {
            let mut w = TraceWriter::new(Cursor::new(Vec::new()), &sample_header(c)).unwrap();
            for r in &recs {
                w.record(r).unwrap();
            }
            let bytes = w.finish_with(Some(&tr)).unwrap().into_inner();
            let (h, got) = read_all(&bytes).unwrap();
            assert_eq!((h.frames, h.cycles), (3, 2));
            assert_eq!(&got[..5], &recs[..]);
            assert_eq!(
                got[5],
                Record::End {
                    frames: 3,
                    cycles: 2,
                    truncated: Some(tr.clone())
                }
            );
        }
        // Version 1: no adopt record, no truncation; what it has reads back.
        let mut w = TraceWriter::with_version(
            Cursor::new(Vec::new()),
            &sample_header(Compression::Zlib(6)),
            1,
        )
        .unwrap();
        assert!(w.record(&recs[3]).is_err());
        for r in &recs[..3] {
            w.record(r).unwrap();
        }
        let bytes = w.finish().unwrap().into_inner();
        assert_eq!(
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]),
            1
        );
        let r = TraceReader::new(&bytes[..]).unwrap();
        assert_eq!(r.version(), 1);
        let (_, got) = read_all(&bytes).unwrap();
        assert_eq!(&got[..3], &recs[..3]);
        assert!(TraceWriter::with_version(
            Cursor::new(Vec::new()),
            &sample_header(Compression::Chunked(1)),
            1
        )
        .is_err());
    }

    /// A file that fails every write once it holds `room` bytes (a full disk).
    struct Disk {
        c: Cursor<Vec<u8>>,
        room: usize,
    }
    impl Write for Disk {
        fn write(&mut self, b: &[u8]) -> io::Result<usize> {
            let pos = self.c.position() as usize;
            let n = b.len().min(self.room.saturating_sub(pos));
            if n == 0 && !b.is_empty() {
                return Err(io::Error::new(io::ErrorKind::StorageFull, "no space left"));
            }
            self.c.write(&b[..n])
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }
    impl Seek for Disk {
        fn seek(&mut self, p: SeekFrom) -> io::Result<u64> {
            self.c.seek(p)
        }
    }
    impl SetLen for Disk {
        fn set_len_to(&mut self, len: u64) -> io::Result<()> {
            self.c.set_len_to(len)
        }
    }

    /// A full disk mid-recording: the file is cut back to its last whole chunk and ends with a
    /// truncated end record naming the first cycle not in it; it reads as a valid trace.
    #[test]
    fn a_full_disk_ends_the_trace_after_its_last_whole_chunk() {
        let h = sample_header(Compression::Chunked(0));
        let step = &sample_records()[0];
        // Room for the header and about 2.5 chunks of steps.
        let room = 200 + CHUNK_TARGET * 5 / 2;
        let mut w = TraceWriter::new(
            Disk {
                c: Cursor::new(Vec::new()),
                room,
            },
            &h,
        )
        .unwrap();
        let mut failed = false;
        for _ in 0..20_000 {
            if w.record(step).is_err() {
                failed = true;
                break;
            }
        }
        assert!(failed, "the disk never filled");
        // The disk frees the cut-off bytes: the end record fits.
        let (disk, tr) = w.finish_after_error("disk full: no space left").unwrap();
        let bytes = disk.c.into_inner();
        assert!(bytes.len() <= room);
        let (hd, got) = read_all(&bytes).unwrap();
        let steps = got
            .iter()
            .filter(|r| matches!(r, Record::Step { .. }))
            .count() as u64;
        assert!(steps > 1000, "{steps}");
        assert_eq!((hd.cycles, tr.cycle), (steps, steps));
        assert_eq!(
            got.last(),
            Some(&Record::End {
                frames: 0,
                cycles: steps,
                truncated: Some(tr)
            })
        );
    }

    /// A flipped byte inside a chunk: the error names the record and the chunk's file byte.
    #[test]
    fn a_flipped_byte_in_a_chunk_names_the_chunk() {
        let bytes = write_bytes(Compression::Chunked(6), &sample_records());
        let hl = TraceReader::new(&bytes[..]).unwrap().header_len() as usize;
        for at in [hl + 12, hl + 40, bytes.len() - 1] {
            let mut v = bytes.clone();
            v[at] ^= 0x10;
            let e = read_all(&v).unwrap_err().to_string();
            assert!(
                e.starts_with("record 0 at body byte 0")
                    && e.contains(&format!("chunk at file byte {hl}")),
                "{at}: {e}"
            );
        }
        let e = read_all(&bytes[..bytes.len() - 3]).unwrap_err().to_string();
        assert!(e.contains("truncated"), "{e}");
    }

    /// A frame rebuilt from a small depth image, with the image kept (a compact frame).
    pub(crate) fn compact_frame() -> FrameIn {
        use crate::sim::camera::DepthIntrinsics;
        let (w, h) = (24, 16);
        let mut depth = vec![0.0f32; w * h];
        let mut stem = vec![false; w * h];
        for (i, z) in depth.iter_mut().enumerate() {
            if i % 7 != 2 {
                *z = 0.35 + 0.0007 * (i % w) as f32 + 2e-5 * ((i * 7919) % 17) as f32;
                stem[i] = (i % w) > 10 && (i % w) < 13;
            }
        }
        let d = DepthFrame {
            intrinsics: DepthIntrinsics {
                fx: 665.0,
                fy: 665.0,
                cx: 36.0,
                cy: 24.0,
                decimation: 3,
            },
            width: w,
            height: h,
            translation: [0.1, -0.2, 0.3],
            rotation: [0.0, 0.6, 0.0, 0.8],
            depth,
            stem,
        };
        let mut f = Box::new(precut_core::cloud::Frame::new());
        d.rebuild(
            0.5,
            Vec3::new(0.1, -0.2, 0.3),
            Vec3::new(0.4, 0.0, 0.2),
            0.7,
            &mut f,
        )
        .unwrap();
        assert!(!f.stem().is_empty() && f.rest().len() > 100);
        FrameIn {
            t_capture: 0.5,
            p_c: f.p_c(),
            p_g: f.p_g(),
            stem_range: 0.7,
            dropped: f.dropped(),
            stem: f.stem().to_vec(),
            rest: f.rest().to_vec(),
            depth: Some(d),
        }
    }

    fn compact_records() -> Vec<Record> {
        let mut recs = sample_records();
        recs.push(Record::Ingest {
            t: 0.5,
            frame: compact_frame(),
            outputs: vec![Value::Text("accepted".into())],
        });
        recs.push(Record::Adopt {
            t: 0.6,
            centre: Some(Vec3::new(0.5, 0.0, 0.25)),
            frame: compact_frame(),
            outputs: vec![],
        });
        recs
    }

    /// Version 3: compact frames read back as their image and its reconstruction, smaller
    /// than their points; version 2 of the same records stores the points.
    #[test]
    fn compact_frames_round_trip_and_are_smaller() {
        let recs = compact_records();
        for c in [Compression::None, Compression::Chunked(6)] {
            let bytes = write_bytes(c, &recs);
            let mut r = TraceReader::new(&bytes[..]).unwrap();
            assert_eq!(r.version(), 3);
            let mut got = Vec::new();
            while let Some(x) = r.next_record().unwrap() {
                got.push(x);
            }
            assert_eq!(r.compact_frames(), 2);
            assert_eq!(&got[..recs.len()], &recs[..]);
        }
        let v3 = write_bytes(Compression::None, &recs).len();
        let mut w = TraceWriter::with_version(
            Cursor::new(Vec::new()),
            &sample_header(Compression::None),
            2,
        )
        .unwrap();
        for r in &recs {
            w.record(r).unwrap();
        }
        let v2 = w.finish().unwrap().into_inner();
        assert!(v3 * 2 < v2.len(), "{v3} vs {}", v2.len());
        let (_, got) = read_all(&v2).unwrap();
        match &got[3] {
            Record::Ingest { frame, .. } => {
                assert!(frame.depth.is_none());
                assert_eq!(frame.rest, compact_frame().rest);
            }
            r => panic!("{r:?}"),
        }
    }

    /// Damaged compact frames: a flipped byte, a cut, a forged digest, a wrong size, an
    /// unknown reconstruction; each is an error naming the record and its file byte.
    #[test]
    fn damaged_compact_frames_are_located_errors() {
        let recs = compact_records();
        let good = write_bytes(Compression::None, &recs);
        let hl = TraceReader::new(&good[..]).unwrap().header_len() as usize;
        // The ingest record is record 3, after the two steps and the first ingest of
        // `sample_records`.
        let at: usize = {
            let mut r = TraceBody::new(&good[hl..], 3);
            for _ in 0..3 {
                r.skip_record().unwrap();
            }
            hl + r.at
        };
        let here = format!("record 3 at body byte {} (file byte {at})", at - hl);
        // The record's fields: kind, t, encoding, common fields (80), counts (8), image.
        let image = at + 1 + 8 + 1 + 80 + 8;
        let err = |b: &[u8]| read_all(b).unwrap_err().to_string();
        // A flipped byte in the digest, in the pixels, in the validity bits.
        let mut mismatches = 0;
        for off in [image + 1, image + FIXED_LEN + 60, image + FIXED_LEN + 3] {
            let mut v = good.clone();
            v[off] ^= 0x04;
            let e = err(&v);
            assert!(e.starts_with(&here), "{off}: {e}");
            mismatches += usize::from(e.contains("reconstruction does not match"));
        }
        assert!(mismatches >= 2);
        // The image's size forged: the record no longer parses where it should.
        let mut v = good.clone();
        v[image + 9..image + 13].copy_from_slice(&[0, 0, 16, 0]);
        assert!(err(&v).starts_with(&here), "{}", err(&v));
        let mut v = good.clone();
        v[image] = 7;
        let e = err(&v);
        assert!(
            e.starts_with(&here) && e.contains("unknown reconstruction 7"),
            "{e}"
        );
        let mut v = good.clone();
        v[at + 9] = 5;
        assert!(err(&v).contains("frame encoding 5"), "{}", err(&v));
        // Cut inside the image.
        let e = err(&good[..image + FIXED_LEN + 10]);
        assert!(e.starts_with(&here) && e.contains("truncated"), "{e}");
        // A chunked body: the chunk's CRC names the chunk and the record.
        let chunked = write_bytes(Compression::Chunked(6), &recs);
        let mut v = chunked.clone();
        let n = v.len();
        v[n - 30] ^= 1;
        let e = err(&v);
        assert!(
            e.contains("chunk at file byte") && e.starts_with("record "),
            "{e}"
        );
    }

    /// Seeded byte mutations of whole traces (flips, overwrites, forged lengths, cuts,
    /// duplicated and deleted spans), compressed and not: never a panic, always records or a
    /// named error.
    #[test]
    fn mutated_traces_never_panic() {
        let mut rng = crate::camera::testutil::XorShift(0x05ee_d601_de11);
        for c in [
            Compression::None,
            Compression::Zlib(6),
            Compression::Chunked(6),
        ] {
            let mut recs = sample_records();
            if !matches!(c, Compression::Zlib(_)) {
                recs.push(Record::Ingest {
                    t: 0.5,
                    frame: compact_frame(),
                    outputs: vec![],
                });
            }
            if matches!(c, Compression::Chunked(_)) {
                recs.push(Record::Adopt {
                    t: 0.07,
                    centre: Some(Vec3::new(0.5, 0.0, 0.25)),
                    frame: sample_frame(),
                    outputs: vec![Value::Text("accepted".into())],
                });
            }
            let base = write_bytes(c, &recs);
            let mut errors = 0;
            for _ in 0..4000 {
                let mut b = base.clone();
                crate::camera::testutil::mutate(&mut rng, &mut b);
                match read_all(&b) {
                    Ok(_) => {}
                    Err(e) => {
                        let s = e.to_string();
                        assert!(s.contains("byte"), "{s}");
                        errors += 1;
                    }
                }
            }
            assert!(
                errors > 3000,
                "{c:?}: only {errors} of 4000 mutations rejected"
            );
        }
    }
}
