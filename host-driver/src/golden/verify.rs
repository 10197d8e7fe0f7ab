//! `precut verify`: rebuild the controller from a trace's header, replay its inputs through the
//! core (no simulator), and compare every output bit for bit.

use std::io::Read;
use std::path::Path;

use precut_core::cloud::{Frame, FRAME_CAP, STEM_CAP};
use precut_core::config::Config;
use precut_core::controller::{Controller, FramePreparer, PreparedFrame};
use precut_core::Vec3;
use serde::Serialize;

use super::fields::{self, Flat, Value};
use super::format::{FrameIn, Record, TraceError, TraceReader, Truncation};

/// The first output that differs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Mismatch {
    /// Index of the record (ingest and step records counted together, 0-based).
    pub record: u64,
    /// "step" or "ingest_frame".
    pub call: &'static str,
    /// The control cycle: for a step its index, for a frame the index of the step that
    /// follows it (frames are handed over before that cycle's step).
    pub cycle: u64,
    /// For an ingest_frame mismatch, the frame's index.
    pub frame: Option<u64>,
    /// The call's time argument [s].
    pub t: f64,
    /// The output's name (`telemetry.p_sb.x`, `qd_c[3]`, `percept.stem.l`, …).
    pub field: String,
    pub recorded: String,
    pub replayed: String,
}

/// What a replay found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Verified {
    /// The file's format version.
    pub format: u32,
    pub scene: String,
    pub seed: u64,
    /// Records replayed (frames and cycles, up to the mismatch, if any).
    pub records: u64,
    /// Frames and cycles replayed (up to the mismatch, if any).
    pub frames: u64,
    pub cycles: u64,
    /// Frames stored as their depth image and rebuilt from it (version 3).
    pub compact_frames: u64,
    /// The controller's phases in the replayed cycles, in the order first seen.
    pub phases_seen: Vec<&'static str>,
    /// The faults the controller latched in the replayed cycles, in the order first seen.
    pub faults_seen: Vec<&'static str>,
    /// Whether the recording ended before its run did (version 2), at which cycle and why.
    pub truncated: Option<Truncation>,
    pub ok: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mismatch: Option<Mismatch>,
}

/// Stack of the replay thread [bytes]: the controller is built by value before it is boxed.
const REPLAY_STACK: usize = 256 << 20;

/// Verifies the trace at `path`. `Err`: the file cannot be read or is malformed.
pub fn verify_file(path: &Path) -> Result<Verified, TraceError> {
    verify(open_trace(path)?)
}

/// Opens the trace at `path` for [`verify`]; the error names the file.
pub fn open_trace(path: &Path) -> Result<std::fs::File, TraceError> {
    std::fs::File::open(path).map_err(|e| {
        TraceError::Io(std::io::Error::new(
            e.kind(),
            format!("cannot open {}: {e}", path.display()),
        ))
    })
}

/// Verifies the trace read from `r`, on a thread with room for the controller.
pub fn verify<R: Read + Send>(r: R) -> Result<Verified, TraceError> {
    std::thread::scope(|s| {
        let h = std::thread::Builder::new()
            .name("precut-verify".into())
            .stack_size(REPLAY_STACK)
            .spawn_scoped(s, move || replay(r))?;
        h.join()
            .map_err(|_| TraceError::Io(std::io::Error::other("the replay thread panicked")))?
    })
}

fn replay<R: Read>(r: R) -> Result<Verified, TraceError> {
    let mut reader = TraceReader::new(r)?;
    let h = reader.header().clone();
    let cfg = Config::from_json(&h.config).map_err(|e| TraceError::Header {
        offset: reader.config_offset(),
        what: format!("configuration: {e}"),
    })?;
    let p_r0 = Vec3::new(h.p_r0[0], h.p_r0[1], h.p_r0[2]);
    let mut ctl = Box::new(Controller::new(&cfg, p_r0).map_err(|e| TraceError::Header {
        offset: 48,
        what: format!("the controller refuses the recorded configuration / p_r0: {e:?}"),
    })?);
    let mut frame = Box::new(Frame::new());
    // The split ingest's two halves, built at the first adopt record (≈ 4 MB).
    let mut split: Option<(Box<FramePreparer>, Box<PreparedFrame>)> = None;
    let mut flat = Flat::new();
    let mut out = Verified {
        format: reader.version(),
        scene: h.scene.clone(),
        seed: h.seed,
        records: 0,
        frames: 0,
        cycles: 0,
        compact_frames: 0,
        phases_seen: Vec::new(),
        faults_seen: Vec::new(),
        truncated: None,
        ok: true,
        mismatch: None,
    };
    while let Some(rec) = reader.next_record()? {
        out.compact_frames = reader.compact_frames();
        let index = out.records;
        let (t, outputs, report) = match rec {
            Record::Ingest {
                t,
                frame: fi,
                outputs,
            } => {
                rebuild(&fi, &mut frame).map_err(|e| reader.record_error(e))?;
                (t, outputs, Some(ctl.ingest_frame(&frame, t)))
            }
            Record::Adopt {
                t,
                centre,
                frame: fi,
                outputs,
            } => {
                rebuild(&fi, &mut frame).map_err(|e| reader.record_error(e))?;
                if split.is_none() {
                    let p = FramePreparer::new(&cfg).map_err(|e| TraceError::Header {
                        offset: reader.config_offset(),
                        what: format!("the frame preparer refuses the configuration: {e:?}"),
                    })?;
                    split = Some((Box::new(p), Box::new(PreparedFrame::new())));
                }
                let report = split.as_mut().map(|(p, prepared)| {
                    p.prepare(&frame, centre, prepared);
                    ctl.adopt_prepared(prepared, t)
                });
                (t, outputs, report)
            }
            Record::Step { t, meas, outputs } => {
                let cmd = ctl.step(&meas, t);
                flat.clear();
                fields::command(&mut flat, &cmd);
                if let Some((field, recorded, replayed)) =
                    compare(&outputs, &flat, |f| fields::command(f, &cmd))
                {
                    out.ok = false;
                    out.mismatch = Some(Mismatch {
                        record: index,
                        call: "step",
                        cycle: out.cycles,
                        frame: None,
                        t,
                        field,
                        recorded,
                        replayed,
                    });
                    return Ok(out);
                }
                let tel = &cmd.telemetry;
                if let Some(p) = tel.phase.map(|p| p.as_str()) {
                    if !out.phases_seen.contains(&p) {
                        out.phases_seen.push(p);
                    }
                }
                if let Some(f) = tel.fault.map(|f| f.as_str()) {
                    if !out.faults_seen.contains(&f) {
                        out.faults_seen.push(f);
                    }
                }
                out.cycles += 1;
                out.records += 1;
                continue;
            }
            Record::End { truncated, .. } => {
                out.truncated = truncated;
                continue;
            }
        };
        let Some(report) = report else { continue };
        flat.clear();
        fields::ingest(&mut flat, &report);
        if let Some((field, recorded, replayed)) =
            compare(&outputs, &flat, |f| fields::ingest(f, &report))
        {
            out.ok = false;
            out.mismatch = Some(Mismatch {
                record: index,
                call: "ingest_frame",
                cycle: out.cycles,
                frame: Some(out.frames),
                t,
                field,
                recorded,
                replayed,
            });
            return Ok(out);
        }
        out.frames += 1;
        out.records += 1;
    }
    Ok(out)
}

/// The first difference between the recorded and the replayed outputs: (name, recorded,
/// replayed). `names` flattens the replayed outputs again with their names.
fn compare(
    recorded: &[Value],
    replayed: &Flat,
    names: impl FnOnce(&mut Flat),
) -> Option<(String, String, String)> {
    let n = recorded.len().max(replayed.values.len());
    let i = (0..n).find(|&i| recorded.get(i) != replayed.values.get(i))?;
    let mut named = Flat::named();
    names(&mut named);
    let field = named.name(i).map_or_else(
        || format!("output {i} (not produced by this build)"),
        str::to_string,
    );
    let show = |v: Option<&Value>| v.map_or_else(|| "<absent>".to_string(), Value::to_string);
    Some((field, show(recorded.get(i)), show(replayed.values.get(i))))
}

/// Fills `f` so that every accessor the core reads gives the recorded frame back: header,
/// points in push order, and the drop counters (each dropped point is pushed again; it is
/// refused for the same reason and counted).
pub fn rebuild(fi: &FrameIn, f: &mut Frame) -> Result<(), String> {
    f.begin(fi.t_capture, fi.p_c, fi.p_g, fi.stem_range)
        .map_err(|e| format!("frame header: {e}"))?;
    let d = fi.dropped;
    if d.stem_full > 0 && fi.stem.len() != STEM_CAP {
        return Err(format!(
            "{} stem points refused as stem-full with only {} stored",
            d.stem_full,
            fi.stem.len()
        ));
    }
    if d.frame_full > 0 && fi.stem.len() + fi.rest.len() != FRAME_CAP {
        return Err(format!(
            "{} points refused as frame-full with only {} stored",
            d.frame_full,
            fi.stem.len() + fi.rest.len()
        ));
    }
    for (i, p) in fi.stem.iter().enumerate() {
        f.push(*p, true)
            .map_err(|e| format!("stem point {i} is refused: {}", e.why))?;
    }
    for _ in 0..d.stem_full {
        let _ = f.push(fi.p_c, true);
    }
    for (i, p) in fi.rest.iter().enumerate() {
        f.push(*p, false)
            .map_err(|e| format!("point {i} is refused: {}", e.why))?;
    }
    for _ in 0..d.frame_full {
        let _ = f.push(fi.p_c, false);
    }
    for _ in 0..d.non_finite {
        let _ = f.push(Vec3::new(f64::NAN, 0.0, 0.0), false);
    }
    let far = fi.p_c + Vec3::new(2.0 * fi.stem_range + 1.0, 0.0, 0.0);
    for _ in 0..d.stem_out_of_range {
        let _ = f.push(far, true);
    }
    if f.dropped() != d || f.stem().len() != fi.stem.len() || f.rest().len() != fi.rest.len() {
        return Err(format!(
            "the frame's drop counters cannot be rebuilt: recorded {d:?}, rebuilt {:?}",
            f.dropped()
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use precut_core::cloud::Dropped;

    #[test]
    fn a_rebuilt_frame_has_the_recorded_points_and_counters() {
        let fi = FrameIn {
            t_capture: 0.5,
            p_c: Vec3::new(0.1, 0.2, 0.3),
            p_g: Vec3::new(0.4, 0.5, 0.6),
            stem_range: 0.7,
            dropped: Dropped {
                non_finite: 4,
                stem_out_of_range: 2,
                frame_full: 0,
                stem_full: 0,
            },
            stem: vec![Vec3::new(0.2, 0.2, 0.3), Vec3::new(0.3, 0.2, 0.3)],
            rest: vec![Vec3::new(9.0, 9.0, 9.0)],
            depth: None,
        };
        let mut f = Box::new(Frame::new());
        rebuild(&fi, &mut f).unwrap();
        assert_eq!(f.dropped(), fi.dropped);
        assert_eq!(f.stem(), &fi.stem[..]);
        assert_eq!(f.rest(), &fi.rest[..]);
        assert_eq!(f.t_capture(), 0.5);
        // Full buffers: the capacity counters are rebuilt too.
        let full = FrameIn {
            dropped: Dropped {
                frame_full: 3,
                stem_full: 5,
                ..Default::default()
            },
            stem: vec![Vec3::new(0.2, 0.2, 0.3); STEM_CAP],
            rest: vec![Vec3::new(1.0, 1.0, 1.0); FRAME_CAP - STEM_CAP],
            ..fi.clone()
        };
        rebuild(&full, &mut f).unwrap();
        assert_eq!(f.dropped(), full.dropped);
        // Inconsistent records are refused with a reason.
        let bad = FrameIn {
            dropped: Dropped {
                stem_full: 1,
                ..Default::default()
            },
            ..fi.clone()
        };
        assert!(rebuild(&bad, &mut f).unwrap_err().contains("stem-full"));
        let far = FrameIn {
            stem: vec![Vec3::new(5.0, 0.0, 0.0)],
            ..fi
        };
        assert!(rebuild(&far, &mut f).unwrap_err().contains("stem point 0"));
    }
}
