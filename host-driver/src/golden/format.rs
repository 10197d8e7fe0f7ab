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

use super::fields::{Value, TEXT_CAP};

/// The first 8 bytes of every trace.
pub const MAGIC: [u8; 8] = *b"PRECUTGT";
/// The format version this build writes and reads.
pub const VERSION: u32 = 1;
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

/// Record kinds (first byte of a record).
const KIND_INGEST: u8 = b'F';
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
}

impl Compression {
    fn code(&self) -> u32 {
        match self {
            Compression::None => 0,
            Compression::Zlib(_) => 1,
        }
    }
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
    /// The last record: the counts again (a cut file has none).
    End { frames: u64, cycles: u64 },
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
        }
    }
}

enum BodyW<W: Write> {
    Plain(BufWriter<W>),
    Zlib(ZlibEncoder<BufWriter<W>>),
}

impl<W: Write> Write for BodyW<W> {
    fn write(&mut self, b: &[u8]) -> io::Result<usize> {
        match self {
            BodyW::Plain(w) => w.write(b),
            BodyW::Zlib(w) => w.write(b),
        }
    }
    fn flush(&mut self) -> io::Result<()> {
        match self {
            BodyW::Plain(w) => w.flush(),
            BodyW::Zlib(w) => w.flush(),
        }
    }
}

/// Writes a trace: the header, then one record per call, then [`TraceWriter::finish`].
pub struct TraceWriter<W: Write + Seek> {
    body: BodyW<W>,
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

impl<W: Write + Seek> TraceWriter<W> {
    /// Writes `h` (its counts are replaced by the records written when finishing).
    pub fn new(mut w: W, h: &Header) -> io::Result<Self> {
        if h.scene.len() > SCENE_CAP || h.config.len() > CONFIG_CAP {
            return Err(io::Error::other("scene name or configuration too long"));
        }
        let mut b = Vec::with_capacity(96 + h.scene.len() + h.config.len());
        b.extend_from_slice(&MAGIC);
        b.extend_from_slice(&VERSION.to_le_bytes());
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
        let w = BufWriter::with_capacity(1 << 16, w);
        let body = match h.compression {
            Compression::None => BodyW::Plain(w),
            Compression::Zlib(level) => {
                BodyW::Zlib(ZlibEncoder::new(w, flate2::Compression::new(level.min(9))))
            }
        };
        Ok(TraceWriter {
            body,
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
        f64s(b, &[t, f.t_capture]);
        vec3(b, &f.p_c);
        vec3(b, &f.p_g);
        f64s(b, &[f.stem_range]);
        let d = f.dropped;
        for c in [d.non_finite, d.stem_out_of_range, d.frame_full, d.stem_full] {
            b.extend_from_slice(&c.to_le_bytes());
        }
        b.extend_from_slice(&(f.stem.len() as u32).to_le_bytes());
        b.extend_from_slice(&(f.rest.len() as u32).to_le_bytes());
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
        values(b, outputs)?;
        self.body.write_all(&self.buf)?;
        self.frames += 1;
        Ok(())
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
        self.body.write_all(&self.buf)?;
        self.cycles += 1;
        Ok(())
    }

    /// Writes `r` as it is (an `End` record finishes the file: use [`TraceWriter::finish`]).
    pub fn record(&mut self, r: &Record) -> io::Result<()> {
        match r {
            Record::Ingest { t, frame, outputs } => self.ingest(*t, &frame.view(), outputs),
            Record::Step { t, meas, outputs } => self.step(*t, meas, outputs),
            Record::End { .. } => Err(io::Error::other("an End record is written by finish")),
        }
    }

    /// Records written so far: (frames, cycles).
    pub fn counts(&self) -> (u64, u64) {
        (self.frames, self.cycles)
    }

    /// Writes the end record, completes the body and patches the header's counts.
    pub fn finish(mut self) -> io::Result<W> {
        let mut end = vec![KIND_END];
        end.extend_from_slice(&self.frames.to_le_bytes());
        end.extend_from_slice(&self.cycles.to_le_bytes());
        self.body.write_all(&end)?;
        let w = match self.body {
            BodyW::Plain(w) => w,
            BodyW::Zlib(z) => z.finish()?,
        };
        let mut w = w.into_inner().map_err(|e| e.into_error())?;
        w.seek(SeekFrom::Start(COUNTS_OFFSET))?;
        w.write_all(&self.frames.to_le_bytes())?;
        w.write_all(&self.cycles.to_le_bytes())?;
        w.seek(SeekFrom::End(0))?;
        w.flush()?;
        Ok(w)
    }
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

enum BodyR<R: Read> {
    Plain(Counted<BufReader<R>>),
    Zlib(Counted<ZlibDecoder<BufReader<R>>>),
}

/// Reads a trace record by record.
pub struct TraceReader<R: Read> {
    header: Header,
    header_len: u64,
    body: BodyR<R>,
    /// Records read so far (ingest and step) and of each kind.
    records: u64,
    frames: u64,
    cycles: u64,
    ended: bool,
    /// Offset of the record being read.
    at: u64,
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
        if version != VERSION {
            return Err(h.err(
                8,
                format!("unknown format version {version} (this build reads version {VERSION})"),
            ));
        }
        let compression = match h.u32("compression")? {
            0 => Compression::None,
            1 => Compression::Zlib(6),
            c => return Err(h.err(12, format!("unknown compression {c} (0 none, 1 zlib)"))),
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
            header_len,
            body,
            records: 0,
            frames: 0,
            cycles: 0,
            ended: false,
            at: 0,
        })
    }

    pub fn header(&self) -> &Header {
        &self.header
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
            Compression::Zlib(_) => None,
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
                return Ok(Some(Record::End { frames, cycles }));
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
                    cycles: 2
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
        v[8] = 2;
        assert_eq!(
            err(&v),
            "header byte 8: unknown format version 2 (this build reads version 1)"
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
        let e = err(&good[..good.len() - 17]);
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

    /// Seeded byte mutations of whole traces (flips, overwrites, forged lengths, cuts,
    /// duplicated and deleted spans), compressed and not: never a panic, always records or a
    /// named error.
    #[test]
    fn mutated_traces_never_panic() {
        let mut rng = crate::camera::testutil::XorShift(0x05ee_d601_de11);
        for c in [Compression::None, Compression::Zlib(6)] {
            let base = write_bytes(c, &sample_records());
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
