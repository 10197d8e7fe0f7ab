//! The simulator's side of `precut sim --mcap`: [`McapBrain`] wraps the core's controller
//! ([`CoreBrain`]) and, besides answering the simulator exactly as `CoreBrain` does, hands
//! every ingested frame and every cycle to the MCAP writer thread. It decides nothing: the
//! labels come from the core's own perception of the frame ([`Brain::explain`]), the points
//! and the controller's p_r, p_sb, p_gd, n_c from the frame and the telemetry.

use super::{label, CycleSample, Event, McapSink};
use crate::sim::core_brain::{measurements, CoreBrain};
use crate::sim::runner::{Brain, BrainStep, Meas};
use precut_core::cloud::Frame;
use precut_core::free_space;

/// [`CoreBrain`] that also writes the run into an MCAP file.
pub struct McapBrain<'a> {
    inner: CoreBrain,
    sink: &'a McapSink,
    /// Frames handed to the writer.
    pub frames: u64,
}

impl<'a> McapBrain<'a> {
    pub fn new(inner: CoreBrain, sink: &'a McapSink) -> Self {
        McapBrain {
            inner,
            sink,
            frames: 0,
        }
    }
}

fn f32x3(p: &precut_core::Vec3) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

impl Brain for McapBrain<'_> {
    fn ingest(&mut self, frame: &Frame, t: f64) {
        let ex = self.inner.explain(frame);
        self.inner.ingest(frame, t);
        let mut points = Vec::with_capacity(frame.stem().len() + frame.rest().len());
        points.extend(frame.stem().iter().map(|p| (f32x3(p), label::STEM)));
        let mut stem_lines = Vec::new();
        match &ex {
            Some(ex) => {
                let p_sb = ex.p_sb;
                points.extend(frame.rest().iter().map(|p| {
                    let blocks =
                        p_sb.is_some_and(|s| free_space::obstacle_dir(&s, ex.r_o, p).is_some());
                    let l = if blocks {
                        label::OBSTACLE
                    } else {
                        label::OTHER
                    };
                    (f32x3(p), l)
                }));
                points.extend(ex.free.iter().map(|p| (f32x3(p), label::FREE)));
                points.extend(ex.blocked.iter().map(|p| (f32x3(p), label::BLOCKED)));
                stem_lines.extend(ex.top);
                stem_lines.extend(ex.bottom);
            }
            None => points.extend(frame.rest().iter().map(|p| (f32x3(p), label::OTHER))),
        }
        self.frames += 1;
        self.sink.send(Event::Frame {
            t,
            points,
            stem_lines,
        });
    }

    fn step(&mut self, m: &Meas, t: f64) -> BrainStep {
        let cmd = self.inner.controller_mut().step(&measurements(m), t);
        let step = self.inner.brain_step(&cmd);
        let tel = cmd.telemetry;
        self.sink.send(Event::Cycle(Box::new(CycleSample {
            row: step.trace_row(t),
            q_c: m.q_c,
            q_g: m.q_g,
            p_r: tel.p_r,
            p_sb: tel.p_sb,
            p_gd: tel.p_gd,
            n_c: tel.n_c,
        })));
        step
    }

    fn explain(&mut self, frame: &Frame) -> Option<crate::sim::runner::Explained> {
        self.inner.explain(frame)
    }
}
