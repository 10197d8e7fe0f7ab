//! `precut run --mcap FILE`: the real-time loop's side of the MCAP writer.
//!
//! The control thread calls [`RunMcap::cycle`] once per cycle: one copy of the cycle's time,
//! measurements and command (all `Copy`) into a preallocated single-producer single-consumer
//! ring of [`RING_CAP`] slots — no allocation, no lock, no wait. When the ring is full (the
//! writer more than [`RING_CAP`] cycles behind) the cycle is dropped and counted, never
//! waited for. The camera thread hands each frame's points over a bounded channel
//! ([`FrameTap`], `try_send`: dropped and counted when full). The writer thread drains both,
//! encodes and writes the same channels as `precut sim --mcap` (frames labelled stem or
//! other: the obstacle and free-space labels need a second perception of the frame, which
//! the run does not spend).

use super::{label, CycleSample, Event, Geometry, McapFile, WriteStats, WriterThread, QUEUE_CAP};
use crate::report::trace::TraceRow;
use anyhow::{Context, Result};
use precut_core::cloud::Frame;
use precut_core::controller::{Command, Measurements};
use precut_core::coordinate::Phase;
use std::cell::UnsafeCell;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;

/// Cycles the ring holds: 2 s at 500 Hz, far more than the writer's pause at a chunk flush.
pub const RING_CAP: usize = 1024;
const _: () = assert!(RING_CAP.is_power_of_two());

/// One control cycle as the control thread leaves it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CycleIn {
    /// Loop time [s].
    pub t: f64,
    pub m: Measurements,
    pub cmd: Command,
}

struct Ring {
    slots: Box<[UnsafeCell<CycleIn>]>,
    /// Slots written (producer only stores).
    head: AtomicUsize,
    /// Slots read (consumer only stores).
    tail: AtomicUsize,
    dropped: AtomicU64,
}

// SAFETY: slot `i % RING_CAP` is written by the producer only while `head - tail < RING_CAP`
// says the consumer is not reading it (`head` is published with Release after the write,
// `tail` with Release after the read, each loaded with Acquire by the other side), so no slot
// is accessed by both threads at once; `CycleIn` is plain `Copy` data.
unsafe impl Sync for Ring {}
unsafe impl Send for Ring {}

impl Ring {
    fn new() -> Self {
        Ring {
            slots: (0..RING_CAP)
                .map(|_| UnsafeCell::new(CycleIn::default()))
                .collect(),
            head: AtomicUsize::new(0),
            tail: AtomicUsize::new(0),
            dropped: AtomicU64::new(0),
        }
    }

    /// Producer: O(1), wait-free.
    fn push(&self, v: &CycleIn) -> bool {
        let h = self.head.load(Ordering::Relaxed);
        let t = self.tail.load(Ordering::Acquire);
        if h.wrapping_sub(t) >= RING_CAP {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        // SAFETY: see the impl above: the consumer is not reading this slot.
        unsafe { *self.slots[h & (RING_CAP - 1)].get() = *v };
        self.head.store(h.wrapping_add(1), Ordering::Release);
        true
    }

    /// Consumer.
    fn pop(&self) -> Option<CycleIn> {
        let t = self.tail.load(Ordering::Relaxed);
        let h = self.head.load(Ordering::Acquire);
        if t == h {
            return None;
        }
        // SAFETY: see the impl above: the producer does not write this slot until `tail`
        // moves past it.
        let v = unsafe { *self.slots[t & (RING_CAP - 1)].get() };
        self.tail.store(t.wrapping_add(1), Ordering::Release);
        Some(v)
    }
}

/// The camera thread's end: each captured frame's points, labelled stem or other.
#[derive(Clone)]
pub struct FrameTap {
    tx: std::sync::mpsc::SyncSender<Event>,
    dropped: Arc<AtomicU64>,
}

impl FrameTap {
    /// Hands `frame` (points in {0}) to the writer; dropped and counted when it is behind.
    pub fn frame(&self, frame: &Frame) {
        let mut points = Vec::with_capacity(frame.stem().len() + frame.rest().len());
        let f = |p: &precut_core::Vec3| [p.x as f32, p.y as f32, p.z as f32];
        points.extend(frame.stem().iter().map(|p| (f(p), label::STEM)));
        points.extend(frame.rest().iter().map(|p| (f(p), label::OTHER)));
        let e = Event::Frame {
            t: frame.t_capture(),
            points,
            stem_lines: Vec::new(),
        };
        if self.tx.try_send(e).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// What the run's MCAP writer did.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct RunMcapStats {
    #[serde(flatten)]
    pub written: WriteStats,
    /// Cycles the ring had no room for.
    pub cycles_dropped: u64,
    /// Frames the channel had no room for.
    pub frames_dropped: u64,
}

/// The control thread's end of `--mcap`, and the writer thread behind it.
pub struct RunMcap {
    ring: Arc<Ring>,
    frames: FrameTap,
    stop: Arc<AtomicBool>,
    writer: WriterThread,
}

/// The simulator's trace row of one command (phase names and undefined grasp quantities as
/// `precut sim` writes them).
fn trace_row(c: &CycleIn, bimanual_seen: &mut bool) -> TraceRow {
    let tel = c.cmd.telemetry;
    let phase = tel.phase.unwrap_or(Phase::Fault);
    *bimanual_seen |= matches!(phase, Phase::Bimanual | Phase::PreCut);
    let known = *bimanual_seen && tel.n_c.is_some();
    let g = |v: f64| known.then_some(v);
    let finite = |d: f64| d.is_finite().then_some(d);
    TraceRow {
        t: c.t,
        phase: phase.as_str(),
        distance: tel.distance,
        theta: tel.theta,
        stem_points: tel.visible_stem_points,
        position_error: g(tel.position_error),
        alignment: g(tel.alignment),
        force: g(tel.force_along_n_c),
        qd_c: c.cmd.qd_c,
        qd_g: c.cmd.qd_g,
        min_arm_clearance: finite(tel.clearance.min_arm.distance),
        min_cell_clearance: finite(tel.clearance.min_cell.distance),
        clearance_damped: tel.clearance.damped,
    }
}

/// How long the writer sleeps when both queues are empty [ms]: one cycle of the paper's loop.
const IDLE_MS: u64 = 2;

impl RunMcap {
    /// Creates `path.tmp` and starts the writer thread (before the real-time part).
    pub fn start(path: &Path, geo: Geometry) -> Result<Self> {
        let tmp = {
            let mut s = path.as_os_str().to_owned();
            s.push(".tmp");
            PathBuf::from(s)
        };
        let mut file = McapFile::create(&tmp, geo)?;
        let ring = Arc::new(Ring::new());
        let (tx, rx) = std::sync::mpsc::sync_channel::<Event>(QUEUE_CAP);
        let stop = Arc::new(AtomicBool::new(false));
        let (ring2, stop2) = (ring.clone(), stop.clone());
        let join = std::thread::Builder::new()
            .name("precut mcap".into())
            .spawn(move || -> Result<WriteStats> {
                let mut busy = std::time::Duration::ZERO;
                let mut bimanual_seen = false;
                loop {
                    let finishing = stop2.load(Ordering::Acquire);
                    let t0 = std::time::Instant::now();
                    let mut any = false;
                    while let Some(c) = ring2.pop() {
                        any = true;
                        let row = trace_row(&c, &mut bimanual_seen);
                        let tel = c.cmd.telemetry;
                        file.event(&Event::Cycle(Box::new(CycleSample {
                            row,
                            q_c: c.m.q_c,
                            q_g: c.m.q_g,
                            p_r: tel.p_r,
                            p_sb: tel.p_sb,
                            p_gd: tel.p_gd,
                            n_c: tel.n_c,
                        })))?;
                    }
                    while let Ok(e) = rx.try_recv() {
                        any = true;
                        file.event(&e)?;
                    }
                    if any {
                        busy += t0.elapsed();
                    }
                    if finishing {
                        break;
                    }
                    if !any {
                        std::thread::sleep(std::time::Duration::from_millis(IDLE_MS));
                    }
                }
                let t0 = std::time::Instant::now();
                let mut stats = file.stats;
                let mut w = file.w;
                w.finish().context("MCAP summary")?;
                let f = w
                    .into_inner()
                    .into_inner()
                    .map_err(|e| e.into_error())
                    .context("MCAP flush")?;
                f.sync_all().context("MCAP sync")?;
                stats.busy_s = (busy + t0.elapsed()).as_secs_f64();
                Ok(stats)
            })
            .context("cannot start the MCAP writer thread")?;
        Ok(RunMcap {
            ring,
            frames: FrameTap {
                tx,
                dropped: Arc::new(AtomicU64::new(0)),
            },
            stop,
            writer: WriterThread::new(join, tmp, path),
        })
    }

    /// The camera thread's end.
    pub fn frame_tap(&self) -> FrameTap {
        self.frames.clone()
    }

    /// Control thread, once per cycle: one 400-byte copy into the ring; no allocation, no
    /// lock, no wait (a full ring drops the cycle and counts it).
    pub fn cycle(&self, t: f64, m: &Measurements, cmd: &Command) {
        self.ring.push(&CycleIn {
            t,
            m: *m,
            cmd: *cmd,
        });
    }

    /// After the loop: drains what is left, completes the file and moves it into place.
    pub fn finish(mut self) -> Result<RunMcapStats> {
        self.stop.store(true, Ordering::Release);
        let written = self.writer.finish()?;
        Ok(RunMcapStats {
            written,
            cycles_dropped: self.ring.dropped.load(Ordering::Relaxed),
            frames_dropped: self.frames.dropped.load(Ordering::Relaxed),
        })
    }
}

impl Drop for RunMcap {
    fn drop(&mut self) {
        // Not finished (an error elsewhere): stop the writer; `writer` then waits for it and
        // leaves no partial file.
        self.stop.store(true, Ordering::Release);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ring_keeps_order_and_drops_when_full() {
        let r = Ring::new();
        for k in 0..RING_CAP {
            assert!(r.push(&CycleIn {
                t: k as f64,
                ..Default::default()
            }));
        }
        assert!(!r.push(&CycleIn::default()));
        assert_eq!(r.dropped.load(Ordering::Relaxed), 1);
        for k in 0..RING_CAP {
            assert_eq!(r.pop().unwrap().t, k as f64);
        }
        assert!(r.pop().is_none());
    }

    #[test]
    fn the_ring_hands_every_cycle_across_threads_in_order() {
        let r = Arc::new(Ring::new());
        let r2 = r.clone();
        const N: usize = 20_000;
        let h = std::thread::spawn(move || {
            let mut k = 0;
            while k < N {
                if r2.push(&CycleIn {
                    t: k as f64,
                    ..Default::default()
                }) {
                    k += 1;
                } else {
                    std::thread::yield_now();
                }
            }
        });
        let mut next = 0;
        while next < N {
            match r.pop() {
                Some(c) => {
                    assert_eq!(c.t, next as f64);
                    next += 1;
                }
                None => std::thread::yield_now(),
            }
        }
        h.join().unwrap();
    }
}
