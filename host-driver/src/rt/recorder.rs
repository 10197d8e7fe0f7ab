//! Recording from the control loop without touching its deadline: a bounded, preallocated,
//! lock-free single-producer single-consumer queue ([`ring`]) from a real-time thread to a
//! writer thread, the shared state that says whether (and why) a recording ended early
//! ([`RecordState`]), and the golden-trace recorder of `precut run --record` built on them
//! ([`TraceRecorder`]).
//!
//! # What the control thread does
//! [`RecordTx::push`] copies one `Copy` item into a preallocated slot and publishes it with one
//! atomic store: no allocation, no lock, no system call, no wait (the writer polls; waking it
//! would be a futex call). When the queue is full — the writer fell behind — the push fails,
//! the recording is marked truncated at that cycle, and the control thread pushes nothing
//! more: the run goes on, the recording ends there with an explicit end record.
//!
//! # What the writer thread does
//! Everything else: it turns the items into records (the core's outputs flattened into
//! values, the frames encoded into byte planes and compressed), writes them, and at the end
//! writes the end record (with the truncation, if any) and renames the finished file into
//! place. A write error (a full disk) ends the recording after its last whole chunk, also with
//! an end record saying at which cycle and why ([`TraceWriter::finish_after_error`]).
//!
//! The queue and the state are generic so that another off-thread writer fed by the control
//! loop (an MCAP log) can share the mechanism.

use std::cell::UnsafeCell;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, AtomicU8, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{anyhow, Context};
use precut_core::cloud::{Dropped, Frame};
use precut_core::config::Config;
use precut_core::controller::{Command, IngestReport, Measurements};
use precut_core::Vec3;
use serde::Serialize;

use crate::golden::compact::DepthFrame;
use crate::golden::fields::{self, Flat};
use crate::golden::format::{Compression, FrameIn, FrameView, Header, TraceWriter, Truncation};
use crate::sim::camera::DepthIntrinsics;
use crate::sim::runner::DepthSource;

// ------------------------------------------------------------------------------ the queue

/// The shared part of a [`ring`].
///
/// # Invariant (why the `unsafe` is sound)
/// `head` (written only by the producer) counts the items pushed, `tail` (written only by the
/// consumer) the items popped; `tail ≤ head ≤ tail + capacity`. Slot `i % capacity` for
/// `tail ≤ i < head` belongs to the consumer, every other slot to the producer. The producer
/// fills a slot before its release store of `head + 1`; the consumer reads it only after an
/// acquire load of `head` shows it, and hands it back with a release store of `tail + 1`
/// that the producer acquires before it writes the slot again. So no slot is accessed by both
/// threads at once.
struct Ring<T> {
    slots: Box<[UnsafeCell<T>]>,
    head: AtomicUsize,
    tail: AtomicUsize,
}

// SAFETY: see the invariant: each slot is accessed by one side at a time, ownership moves
// with release/acquire on `head` and `tail`; `T: Send` lets a slot's value move between them.
unsafe impl<T: Send> Sync for Ring<T> {}
unsafe impl<T: Send> Send for Ring<T> {}

/// The producing side of a [`ring`] (the real-time thread).
pub struct RingTx<T> {
    ring: Arc<Ring<T>>,
}

/// The consuming side of a [`ring`] (the writer thread).
pub struct RingRx<T> {
    ring: Arc<Ring<T>>,
}

/// A bounded SPSC queue over `slots` (its length is the capacity, at least 1). The slots are
/// allocated by the caller, once, before anything real-time; they are reused, never freed
/// or grown while the queue lives.
pub fn ring<T: Send>(slots: Vec<T>) -> (RingTx<T>, RingRx<T>) {
    assert!(!slots.is_empty(), "a ring needs at least one slot");
    let ring = Arc::new(Ring {
        slots: slots.into_iter().map(UnsafeCell::new).collect(),
        head: AtomicUsize::new(0),
        tail: AtomicUsize::new(0),
    });
    (RingTx { ring: ring.clone() }, RingRx { ring })
}

impl<T: Send> RingTx<T> {
    /// Fills the next free slot with `fill` and publishes it; `false` (and `fill` not called)
    /// when the queue is full. Wait-free: two atomic loads and one store.
    pub fn try_push(&mut self, fill: impl FnOnce(&mut T)) -> bool {
        let r = &*self.ring;
        let head = r.head.load(Ordering::Relaxed);
        let tail = r.tail.load(Ordering::Acquire);
        if head.wrapping_sub(tail) >= r.slots.len() {
            return false;
        }
        // SAFETY: `head − tail < capacity`, so slot `head` is the producer's (invariant).
        fill(unsafe { &mut *r.slots[head % r.slots.len()].get() });
        r.head.store(head.wrapping_add(1), Ordering::Release);
        true
    }

    /// Items pushed and not yet popped.
    pub fn len(&self) -> usize {
        let r = &*self.ring;
        r.head
            .load(Ordering::Relaxed)
            .wrapping_sub(r.tail.load(Ordering::Acquire))
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn capacity(&self) -> usize {
        self.ring.slots.len()
    }
}

impl<T: Send> RingRx<T> {
    /// The oldest item not popped yet, if any (it stays in the queue until [`RingRx::pop`]).
    pub fn front(&mut self) -> Option<&mut T> {
        let r = &*self.ring;
        let tail = r.tail.load(Ordering::Relaxed);
        if r.head.load(Ordering::Acquire) == tail {
            return None;
        }
        // SAFETY: `tail < head`, so slot `tail` is the consumer's (invariant).
        Some(unsafe { &mut *r.slots[tail % r.slots.len()].get() })
    }

    /// Hands the front slot back to the producer (nothing when empty).
    pub fn pop(&mut self) {
        let r = &*self.ring;
        let tail = r.tail.load(Ordering::Relaxed);
        if r.head.load(Ordering::Acquire) != tail {
            r.tail.store(tail.wrapping_add(1), Ordering::Release);
        }
    }
}

// ------------------------------------------------------------------------------ the state

/// Why a recording ended before its run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum CutReason {
    /// The control thread found the cycle queue full.
    WriterBehind = 1,
    /// A frame the controller adopted was not in the frame queue (it was full).
    FrameQueueFull = 2,
    /// The file could not be written (a full disk, an I/O error).
    WriteFailed = 3,
}

impl CutReason {
    pub fn as_str(&self) -> &'static str {
        match self {
            CutReason::WriterBehind => "writer behind: the cycle queue was full",
            CutReason::FrameQueueFull => {
                "writer behind: an adopted frame was not in the full frame queue"
            }
            CutReason::WriteFailed => "the file could not be written",
        }
    }

    fn from_u8(b: u8) -> Option<CutReason> {
        match b {
            1 => Some(CutReason::WriterBehind),
            2 => Some(CutReason::FrameQueueFull),
            3 => Some(CutReason::WriteFailed),
            _ => None,
        }
    }
}

/// Whether a recording still runs, shared by the control thread and the writer; atomics
/// only (the control thread reads it every cycle).
#[derive(Debug, Default)]
pub struct RecordState {
    /// 0 while recording, else a [`CutReason`] (the first one wins).
    cut: AtomicU8,
    /// The first cycle not recorded, once cut.
    cycle: AtomicU64,
    /// Set by the owner to end the writer once the queue is drained.
    stop: AtomicU8,
}

impl RecordState {
    /// Marks the recording cut at `cycle` (the first reason wins). Lock-free, no system call.
    pub fn cut(&self, cycle: u64, why: CutReason) {
        if self
            .cut
            .compare_exchange(0, why as u8, Ordering::AcqRel, Ordering::Acquire)
            .is_ok()
        {
            self.cycle.store(cycle, Ordering::Release);
        }
    }

    /// The reason and cycle, once cut.
    pub fn cut_at(&self) -> Option<(CutReason, u64)> {
        CutReason::from_u8(self.cut.load(Ordering::Acquire))
            .map(|w| (w, self.cycle.load(Ordering::Acquire)))
    }

    pub fn is_cut(&self) -> bool {
        self.cut.load(Ordering::Relaxed) != 0
    }
}

/// The control thread's end of a recording: a [`RingTx`] that marks the recording cut when
/// it is full.
pub struct RecordTx<T> {
    tx: RingTx<T>,
    state: Arc<RecordState>,
}

impl<T: Send> RecordTx<T> {
    /// Queues one item of `cycle`; nothing once the recording is cut. Wait-free, no
    /// allocation, no lock, no system call.
    pub fn push(&mut self, cycle: u64, fill: impl FnOnce(&mut T)) {
        if self.state.is_cut() {
            return;
        }
        if !self.tx.try_push(fill) {
            self.state.cut(cycle, CutReason::WriterBehind);
        }
    }

    pub fn state(&self) -> &RecordState {
        &self.state
    }
}

// ------------------------------------------------------------------------------ the trace

/// One control-thread event of a recorded run.
// The variants differ in size (a `Command` is large): every slot of the preallocated ring has
// the largest size anyway, and boxing the big variant would allocate on the control thread.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug)]
pub enum CycleItem {
    /// An unused slot.
    Empty,
    /// `adopt_prepared(prepared, t)` of the frame captured at `t_capture`, and its report.
    Adopt {
        t: f64,
        t_capture: f64,
        report: IngestReport,
    },
    /// `step(meas, t)` and its command.
    Step {
        t: f64,
        meas: Measurements,
        cmd: Command,
    },
}

/// One frame as the camera thread prepared it: the frame and the pair index's centre.
pub struct FrameItem {
    pub frame: FrameIn,
    pub centre: Option<Vec3>,
    /// The depth image the frame was built from, when the source has one (`image_valid`);
    /// its buffers are kept between uses.
    pub image: DepthFrame,
    pub image_valid: bool,
}

impl FrameItem {
    /// Empty; its buffers grow to the frames' size on first use (off the control thread).
    fn new() -> Self {
        FrameItem {
            frame: FrameIn {
                t_capture: 0.0,
                p_c: Vec3::zeros(),
                p_g: Vec3::zeros(),
                stem_range: 0.0,
                dropped: Dropped::default(),
                stem: Vec::new(),
                rest: Vec::new(),
                depth: None,
            },
            centre: None,
            image: DepthFrame::empty(DepthIntrinsics {
                fx: 0.0,
                fy: 0.0,
                cx: 0.0,
                cy: 0.0,
                decimation: 1,
            }),
            image_valid: false,
        }
    }

    fn fill(&mut self, f: &Frame, centre: Option<Vec3>, depth: Option<&DepthSource<'_>>) {
        self.image_valid = depth.is_some();
        if let Some(src) = depth {
            self.image.copy_from(src);
        }
        let fi = &mut self.frame;
        fi.t_capture = f.t_capture();
        fi.p_c = f.p_c();
        fi.p_g = f.p_g();
        fi.stem_range = f.stem_range();
        fi.dropped = f.dropped();
        fi.stem.clear();
        fi.stem.extend_from_slice(f.stem());
        fi.rest.clear();
        fi.rest.extend_from_slice(f.rest());
        self.centre = centre;
    }
}

/// Cycles the control queue holds [items]: 4,096 cycles are 8 s at 500 Hz, far longer than
/// the writer needs for a frame (tens of ms), so only a writer that has stopped fills it.
pub const CYCLE_QUEUE: usize = 4096;
/// Frames the camera queue holds: 32 frames are ≈ 1 s at 30 Hz. The writer empties it every
/// poll (1 ms) into its window, so it only fills while the writer thread gets no CPU at all.
/// Its slots grow to the frames' size on first use (≈ 0.7 MB for a lab frame of 30,000
/// points, at most 1.1 MB): the camera thread may allocate, the control thread never touches
/// them.
pub const FRAME_QUEUE: usize = 32;
/// Frames the writer keeps after taking them from the queue, waiting for their adoption to
/// come out of the cycle queue [frames]: 96 frames are 3.2 s at 30 Hz, so the writer may be
/// up to 3 s behind on the cycles (a loaded machine starving it) before a frame it still
/// needs is dropped — then the recording ends there, saying so. At most ≈ 100 MB for lab
/// frames, used only while the writer is behind.
const FRAME_WINDOW: usize = 96;
/// How long the writer sleeps when both queues are empty [ms].
const WRITER_POLL_MS: u64 = 1;

/// What to record, and how.
#[derive(Clone, Debug)]
pub struct RecordSpec {
    pub path: PathBuf,
    /// zlib level of the chunks (0–9).
    pub level: u32,
    /// Stop both arms when the recording is cut (`--record-required`).
    pub required: bool,
    /// The header's scene name and seed (information).
    pub scene: String,
    pub seed: u64,
}

/// What a recording wrote (in the summary of `precut run`).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct RecordReport {
    pub path: String,
    pub frames: u64,
    pub cycles: u64,
    pub bytes: u64,
    /// `null`, or at which cycle and why the recording ended before the run.
    pub truncated: Option<Truncation>,
}

/// The control thread's and the camera thread's ends of a recording, and its writer thread.
pub struct TraceRecorder {
    pub cycles: RecordTx<CycleItem>,
    frames: Option<RingTx<FrameItem>>,
    writer: Option<std::thread::JoinHandle<anyhow::Result<RecordReport>>>,
}

/// The camera thread's end: it queues each frame it prepared (with the centre it used) before
/// it publishes the prepared frame, so the writer has it when the adoption comes.
pub struct FrameTx {
    tx: RingTx<FrameItem>,
}

impl FrameTx {
    /// Queues a copy of `f`; a full queue drops it (the writer then finds it missing only if
    /// the controller adopts it, and ends the recording there).
    pub fn push(&mut self, f: &Frame, centre: Option<Vec3>, depth: Option<&DepthSource<'_>>) {
        let _ = self.tx.try_push(|slot| slot.fill(f, centre, depth));
    }
}

fn tmp_path(out: &Path) -> anyhow::Result<PathBuf> {
    let name = out
        .file_name()
        .ok_or_else(|| anyhow!("--record {} names no file", out.display()))?;
    Ok(out.with_file_name(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    )))
}

impl TraceRecorder {
    /// Creates the file (a temporary next to `spec.path`, renamed when finished), writes the
    /// header, allocates both queues and starts the writer thread. Called before anything
    /// real-time.
    pub fn start(
        spec: &RecordSpec,
        cfg: &Config,
        p_r0: Vec3,
        duration: f64,
    ) -> anyhow::Result<Self> {
        let header = Header {
            compression: Compression::Chunked(spec.level.min(9)),
            frames: 0,
            cycles: 0,
            seed: spec.seed,
            duration,
            p_r0: [p_r0.x, p_r0.y, p_r0.z],
            scene: spec.scene.clone(),
            config: crate::golden::record::config_bytes(cfg)?,
        };
        let tmp = tmp_path(&spec.path)?;
        let file = File::create(&tmp)
            .with_context(|| format!("--record: cannot create {}", tmp.display()))?;
        let w = TraceWriter::new(file, &header)
            .with_context(|| format!("--record: cannot write {}", tmp.display()))?;
        let state = Arc::new(RecordState::default());
        let (ctx, crx) = ring(vec![CycleItem::Empty; CYCLE_QUEUE]);
        let (ftx, frx) = ring((0..FRAME_QUEUE).map(|_| FrameItem::new()).collect());
        let st = state.clone();
        let out = spec.path.clone();
        let writer = std::thread::Builder::new()
            .name("precut record".into())
            .spawn(move || writer_thread(w, crx, frx, st, tmp, out))
            .context("starting the recording thread")?;
        Ok(TraceRecorder {
            cycles: RecordTx { tx: ctx, state },
            frames: Some(ftx),
            writer: Some(writer),
        })
    }

    /// The camera thread's end (once).
    pub fn frame_tx(&mut self) -> Option<FrameTx> {
        self.frames.take().map(|tx| FrameTx { tx })
    }

    /// Queues an adoption (control thread).
    pub fn adopt(&mut self, cycle: u64, t: f64, t_capture: f64, report: &IngestReport) {
        let report = *report;
        self.cycles.push(cycle, |s| {
            *s = CycleItem::Adopt {
                t,
                t_capture,
                report,
            }
        });
    }

    /// Queues a step (control thread).
    pub fn step(&mut self, cycle: u64, t: f64, meas: &Measurements, cmd: &Command) {
        let (meas, cmd) = (*meas, *cmd);
        self.cycles
            .push(cycle, |s| *s = CycleItem::Step { t, meas, cmd });
    }

    /// Whether the recording was cut, at which cycle and why.
    pub fn cut_at(&self) -> Option<(CutReason, u64)> {
        self.cycles.state.cut_at()
    }

    /// Lets the writer drain the queue, finish the file and rename it into place.
    pub fn finish(mut self) -> anyhow::Result<RecordReport> {
        self.cycles.state.stop.store(1, Ordering::Release);
        self.writer
            .take()
            .ok_or_else(|| anyhow!("the recorder was finished twice"))?
            .join()
            .map_err(|_| anyhow!("the recording thread panicked"))?
    }
}

impl Drop for TraceRecorder {
    fn drop(&mut self) {
        self.cycles.state.stop.store(1, Ordering::Release);
        if let Some(j) = self.writer.take() {
            let _ = j.join();
        }
    }
}

/// The writer thread: drains the cycle queue in order, takes each adopted frame from the frame
/// queue, writes the records, finishes the file.
fn writer_thread(
    mut w: TraceWriter<File>,
    mut cycles: RingRx<CycleItem>,
    mut frames: RingRx<FrameItem>,
    state: Arc<RecordState>,
    tmp: PathBuf,
    out: PathBuf,
) -> anyhow::Result<RecordReport> {
    let mut flat = Flat::new();
    // The frame a depth image is rebuilt into before it is stored compactly.
    let mut scratch = Box::new(Frame::new());
    let mut window: std::collections::VecDeque<FrameItem> =
        std::collections::VecDeque::with_capacity(FRAME_WINDOW + 1);
    let mut spares: Vec<FrameItem> = Vec::new();
    let mut failed: Option<std::io::Error> = None;
    // The writer's own cut (a missing frame): stop writing, keep draining.
    let mut stopped = false;
    loop {
        let mut worked = false;
        worked |= pull_frames(&mut frames, &mut window, &mut spares);
        while let Some(item) = cycles.front() {
            let item = *item;
            cycles.pop();
            worked = true;
            if stopped || failed.is_some() {
                continue;
            }
            let r = match item {
                CycleItem::Empty => Ok(()),
                CycleItem::Step { t, meas, cmd } => {
                    flat.clear();
                    fields::command(&mut flat, &cmd);
                    w.step(t, &meas, &flat.values)
                }
                CycleItem::Adopt {
                    t,
                    t_capture,
                    report,
                } => {
                    // Each frame was queued before it could be adopted: take the newest ones.
                    pull_frames(&mut frames, &mut window, &mut spares);
                    // Frames before this one were superseded in the hand-off, never adopted.
                    while window
                        .front()
                        .is_some_and(|f| f.frame.t_capture < t_capture)
                    {
                        spares.extend(window.pop_front());
                    }
                    match window.front() {
                        Some(f) if f.frame.t_capture.to_bits() == t_capture.to_bits() => {
                            flat.clear();
                            fields::ingest(&mut flat, &report);
                            // Stored as its depth image when rebuilding from it gives the
                            // frame bit for bit (checked here, on the writer thread).
                            let view = f.frame.view();
                            let view = if f.image_valid
                                && f.image.reproduces_points(&view, &mut scratch)
                            {
                                FrameView {
                                    depth: Some(&f.image),
                                    ..view
                                }
                            } else {
                                view
                            };
                            w.adopt(t, f.centre, &view, &flat.values)
                        }
                        _ => {
                            state.cut(w.counts().1, CutReason::FrameQueueFull);
                            stopped = true;
                            Ok(())
                        }
                    }
                }
            };
            if let Err(e) = r {
                state.cut(w.counts().1, CutReason::WriteFailed);
                failed = Some(e);
            }
        }
        if state.stop.load(Ordering::Acquire) != 0 && cycles.front().is_none() {
            break;
        }
        if !worked {
            std::thread::sleep(Duration::from_millis(WRITER_POLL_MS));
        }
    }
    let done = match failed {
        Some(e) => w
            .finish_after_error(&format!("{}: {e}", CutReason::WriteFailed.as_str()))
            .map(|(f, tr)| (f, Some(tr))),
        None => {
            let tr = state.cut_at().map(|(why, _)| Truncation {
                cycle: w.counts().1,
                why: why.as_str().to_string(),
            });
            w.finish_with(tr.as_ref()).map(|f| (f, tr))
        }
    };
    let result = (|| -> anyhow::Result<RecordReport> {
        let (file, truncated) =
            done.with_context(|| format!("--record: writing {}", tmp.display()))?;
        file.sync_all()
            .with_context(|| format!("--record: writing {}", tmp.display()))?;
        let bytes = file.metadata().map(|m| m.len()).unwrap_or(0);
        drop(file);
        std::fs::rename(&tmp, &out)
            .with_context(|| format!("--record: cannot write {}", out.display()))?;
        let (frames, cycles) = read_counts(&out).unwrap_or((0, 0));
        Ok(RecordReport {
            path: out.display().to_string(),
            frames,
            cycles,
            bytes,
            truncated,
        })
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Moves the queued frames into the writer's window (swapping buffers, so nothing is copied
/// or allocated once the spares exist); `true` if there were any.
fn pull_frames(
    frames: &mut RingRx<FrameItem>,
    window: &mut std::collections::VecDeque<FrameItem>,
    spares: &mut Vec<FrameItem>,
) -> bool {
    let mut any = false;
    while let Some(f) = frames.front() {
        let mut mine = spares.pop().unwrap_or_else(FrameItem::new);
        std::mem::swap(&mut mine, f);
        frames.pop();
        window.push_back(mine);
        if window.len() > FRAME_WINDOW {
            spares.extend(window.pop_front());
        }
        any = true;
    }
    any
}

/// The frame and cycle counts of a finished trace's header.
fn read_counts(path: &Path) -> Option<(u64, u64)> {
    let r = crate::golden::format::TraceReader::new(File::open(path).ok()?).ok()?;
    Some((r.header().frames, r.header().cycles))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two threads: every item arrives once, in order, whole; a full queue refuses.
    #[test]
    fn the_ring_delivers_in_order_and_refuses_when_full() {
        let (mut tx, mut rx) = ring(vec![[0u64; 16]; 4]);
        for v in 1..=4u64 {
            assert!(tx.try_push(|s| s.fill(v)));
        }
        assert!(!tx.try_push(|_| panic!("full: not called")));
        assert_eq!(rx.front().map(|s| s[0]), Some(1));
        rx.pop();
        assert!(tx.try_push(|s| s.fill(5)));
        for v in 2..=5 {
            assert_eq!(rx.front().map(|s| s[15]), Some(v));
            rx.pop();
        }
        assert!(rx.front().is_none());
        const N: u64 = 200_000;
        let producer = std::thread::spawn(move || {
            let mut v = 1;
            while v <= N {
                if tx.try_push(|s| s.fill(v)) {
                    v += 1;
                }
            }
        });
        let mut want = 1;
        let t0 = std::time::Instant::now();
        while want <= N {
            if let Some(s) = rx.front() {
                assert!(s.iter().all(|x| *x == want), "torn or out of order");
                rx.pop();
                want += 1;
            }
            assert!(t0.elapsed() < Duration::from_secs(60));
        }
        producer.join().unwrap();
    }

    /// An adoption whose frame never reached the queue: the writer ends the trace there with
    /// a truncated end record naming the cycle and why; the control side sees the cut; what
    /// was recorded verifies.
    #[test]
    fn a_lost_frame_ends_the_recording_with_its_cycle_and_reason() {
        // Room for the controller, which is built by value before it is boxed.
        std::thread::Builder::new()
            .stack_size(256 << 20)
            .spawn(lost_frame)
            .unwrap()
            .join()
            .unwrap();
    }

    fn lost_frame() {
        let cfg = crate::rt::source::load_config(None).unwrap();
        let dir = std::env::temp_dir().join(format!("precut-recorder-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let spec = RecordSpec {
            path: dir.join("cut.trace"),
            level: 1,
            required: true,
            scene: "unit".into(),
            seed: 0,
        };
        let p_r0 = Vec3::new(0.6, 0.0, 0.4);
        let mut rec = TraceRecorder::start(&spec, &cfg, p_r0, 1.0).unwrap();
        // The steps replay through a controller built from the same configuration.
        let mut ctl = Box::new(precut_core::controller::Controller::new(&cfg, p_r0).unwrap());
        use std::f64::consts::FRAC_PI_2;
        let meas = Measurements {
            q_c: [0.0, -2.2, 2.0, 0.2, FRAC_PI_2, 0.0],
            q_g: [0.0, -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2, 0.0],
            ..Default::default()
        };
        for k in 0..5u64 {
            let t = k as f64 * 0.002;
            let cmd = ctl.step(&meas, t);
            rec.step(k, t, &meas, &cmd);
        }
        rec.adopt(5, 0.01, 0.009, &IngestReport::Stale);
        let t0 = std::time::Instant::now();
        while rec.cut_at().is_none() {
            assert!(t0.elapsed() < Duration::from_secs(60), "never cut");
            std::thread::sleep(Duration::from_millis(1));
        }
        assert_eq!(rec.cut_at(), Some((CutReason::FrameQueueFull, 5)));
        // Nothing more is recorded after the cut.
        rec.step(5, 0.01, &meas, &Command::default());
        let report = rec.finish().unwrap();
        let tr = report.truncated.clone().unwrap();
        assert_eq!((report.frames, report.cycles, tr.cycle), (0, 5, 5));
        assert!(tr.why.contains("frame"), "{tr:?}");
        let v = crate::golden::verify_file(&spec.path).unwrap();
        assert!(v.ok, "{v:?}");
        assert_eq!(v.truncated, Some(tr));
        assert_eq!(v.cycles, 5);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_first_cut_wins() {
        let s = RecordState::default();
        assert_eq!(s.cut_at(), None);
        s.cut(7, CutReason::WriterBehind);
        s.cut(9, CutReason::WriteFailed);
        assert_eq!(s.cut_at(), Some((CutReason::WriterBehind, 7)));
    }
}
