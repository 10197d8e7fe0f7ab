//! MCAP out: a run as one file that Foxglove opens (`precut sim --mcap FILE`).
//!
//! Layer: may import `sim`, `report` and the bottom rooms (`error`, `paper`, `progress`); nothing
//! above (`rt` and `cli` call it).
//!
//! Channels (all JSON with a JSON Schema, [`schemas`]):
//! - `/precut/cloud` (`foxglove.PointCloud`, frame `world`): every frame the controller
//!   ingested, its points in {0} with a `label` field — 1 stem, 2 obstacle (a non-stem point
//!   that blocks a free-space direction around p_sb, as the core's `obstacle_dir` says), 0 any
//!   other point — and the free-space samples of §III-A as points labelled 3 (free) and 4
//!   (blocked or behind the plane);
//! - `/tf` (`foxglove.FrameTransforms`): both arms' base and DH link frames, the camera {C}
//!   and the gripper {G}, from the core's forward kinematics at the measured joints, every
//!   [`TF_EVERY`] cycles;
//! - `/precut/scene` (`foxglove.SceneUpdate`): the ROI sphere (p_r, radius r), p_sb, p_gd and
//!   n_c (an arrow from p_gd), with the TF; the stem lines (the fitted top and bottom
//!   segments) with each frame;
//! - `/precut/telemetry` (`precut.Telemetry`): every control cycle, the `trace.csv` columns.
//!
//! `precut run --mcap FILE` writes the same channels from the real-time loop ([`run`]).
//!
//! Writing happens on its own thread ([`McapSink`]): the producer hands over owned
//! [`Event`]s through a bounded channel; the writer encodes, compresses (zstd chunks) and
//! writes them into `FILE.tmp`, renamed to `FILE` only when the file is complete, so a failed
//! run leaves no half-written MCAP.

pub mod run;
pub mod schemas;
pub mod sim;

use anyhow::{Context, Result};
use precut_core::Vec3;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Frame transforms and the scene are written every this many control cycles: 10 cycles of
/// 2 ms = 50 Hz, smooth to the eye, a tenth of the bytes of every cycle.
pub const TF_EVERY: u64 = 10;

/// Events in flight between the producer and the writer thread: 64 cycles' worth (0.13 s at
/// 500 Hz) before a producer that outpaces the writer waits.
pub const QUEUE_CAP: usize = 64;

/// Point labels of `/precut/cloud`.
pub mod label {
    /// A point that is neither a stem point nor an obstacle.
    pub const OTHER: u8 = 0;
    /// A stem point.
    pub const STEM: u8 = 1;
    /// A non-stem point that blocks a free-space direction around p_sb.
    pub const OBSTACLE: u8 = 2;
    /// A free-space sample that is free.
    pub const FREE: u8 = 3;
    /// A free-space sample that is blocked or behind the plane.
    pub const BLOCKED: u8 = 4;
}

/// One control cycle as written: the trace row, the joints and the controller's points.
#[derive(Clone, Debug, PartialEq)]
pub struct CycleSample {
    pub row: crate::report::trace::TraceRow,
    /// Measured joints of the camera and the grasping arm [rad].
    pub q_c: [f64; 6],
    pub q_g: [f64; 6],
    /// ROI center p_r [m].
    pub p_r: Vec3,
    pub p_sb: Option<Vec3>,
    pub p_gd: Option<Vec3>,
    pub n_c: Option<Vec3>,
}

/// What the writer thread receives.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// One ingested frame at time `t` [s]: labelled points in {0}, and the stem lines.
    Frame {
        t: f64,
        points: Vec<([f32; 3], u8)>,
        stem_lines: Vec<(Vec3, Vec3)>,
    },
    /// One control cycle at time `row.t`.
    Cycle(Box<CycleSample>),
}

/// What the writer did: for the closing note and the run summary.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct WriteStats {
    pub clouds: u64,
    pub transforms: u64,
    pub scenes: u64,
    pub telemetry: u64,
    /// File size [bytes].
    pub bytes: u64,
    /// Time the writer thread spent encoding and writing [s].
    pub busy_s: f64,
}

/// The arms' geometry the writer needs for the frames.
#[derive(Clone, Copy, Debug)]
pub struct Geometry {
    pub kin_c: precut_core::kinematics::ArmKinematics,
    pub kin_g: precut_core::kinematics::ArmKinematics,
    /// ROI radius r [m].
    pub r: f64,
}

impl Geometry {
    /// The arms and ROI radius of a configuration.
    pub fn of(cfg: &precut_core::config::Config) -> Self {
        Geometry {
            kin_c: precut_core::kinematics::ArmKinematics::new(&cfg.arms.camera),
            kin_g: precut_core::kinematics::ArmKinematics::new(&cfg.arms.grasp),
            r: cfg.camera_arm.r,
        }
    }
}

fn time(t: f64) -> Value {
    let ns = ns(t);
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn ns(t: f64) -> u64 {
    if t.is_finite() && t > 0.0 {
        (t * 1e9).round() as u64
    } else {
        0
    }
}

fn v3(p: &Vec3) -> Value {
    json!({"x": p.x, "y": p.y, "z": p.z})
}

const IDENTITY_POSE: fn() -> Value = || json!({"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}});

fn color(r: f64, g: f64, b: f64, a: f64) -> Value {
    json!({"r": r, "g": g, "b": b, "a": a})
}

/// Standard base64 (RFC 4648 §4, with padding).
pub fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for c in bytes.chunks(3) {
        let b = [c[0], *c.get(1).unwrap_or(&0), *c.get(2).unwrap_or(&0)];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= c.len() {
                s.push(A[((n >> (18 - 6 * k)) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

/// Bytes of one packed point: x, y, z as f32, then the label.
const POINT_STRIDE: usize = 13;

fn point_cloud(t: f64, points: &[([f32; 3], u8)]) -> Value {
    let mut data = Vec::with_capacity(points.len() * POINT_STRIDE);
    for (p, l) in points {
        for c in p {
            data.extend_from_slice(&c.to_le_bytes());
        }
        data.push(*l);
    }
    json!({
        "timestamp": time(t),
        "frame_id": "world",
        "pose": IDENTITY_POSE(),
        "point_stride": POINT_STRIDE,
        "fields": [
            {"name": "x", "offset": 0, "type": 7},
            {"name": "y", "offset": 4, "type": 7},
            {"name": "z", "offset": 8, "type": 7},
            {"name": "label", "offset": 12, "type": 1},
        ],
        "data": base64(&data),
    })
}

fn transform(t: f64, child: &str, m: &nalgebra::IsometryMatrix3<f64>) -> Value {
    let q = nalgebra::UnitQuaternion::from_rotation_matrix(&m.rotation);
    let tr = m.translation.vector;
    json!({
        "timestamp": time(t),
        "parent_frame_id": "world",
        "child_frame_id": child,
        "translation": {"x": tr.x, "y": tr.y, "z": tr.z},
        "rotation": {"x": q.i, "y": q.j, "z": q.k, "w": q.w},
    })
}

fn frame_transforms(g: &Geometry, c: &CycleSample) -> Value {
    let t = c.row.t;
    let mut tf = Vec::with_capacity(18);
    for (arm, kin, q, tool) in [
        ("camera_arm", &g.kin_c, &c.q_c, "camera"),
        ("grasp_arm", &g.kin_g, &c.q_g, "gripper"),
    ] {
        for (i, m) in kin.link_frames(q).iter().enumerate() {
            let name = if i == 0 {
                format!("{arm}/base")
            } else {
                format!("{arm}/link{i}")
            };
            tf.push(transform(t, &name, m));
        }
        tf.push(transform(t, tool, &kin.fk_matrix(q)));
    }
    json!({ "transforms": tf })
}

fn entity(t: f64, id: &str, spheres: Vec<Value>, lines: Vec<Value>, arrows: Vec<Value>) -> Value {
    json!({
        "timestamp": time(t),
        "frame_id": "world",
        "id": id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": false,
        "metadata": [],
        "arrows": arrows,
        "cubes": [],
        "spheres": spheres,
        "cylinders": [],
        "lines": lines,
        "triangles": [],
        "texts": [],
        "models": [],
    })
}

fn sphere(p: &Vec3, d: f64, c: Value) -> Value {
    json!({
        "pose": {"position": v3(p), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
        "size": {"x": d, "y": d, "z": d},
        "color": c,
    })
}

/// The arrow along `n` from `p` (Foxglove's arrows point along their pose's +x).
fn arrow(p: &Vec3, n: &Vec3, len: f64, c: Value) -> Value {
    let x = Vec3::new(1.0, 0.0, 0.0);
    let q = nalgebra::UnitQuaternion::rotation_between(&x, n).unwrap_or_else(|| {
        nalgebra::UnitQuaternion::from_axis_angle(&Vec3::z_axis(), std::f64::consts::PI)
    });
    json!({
        "pose": {"position": v3(p), "orientation": {"x": q.i, "y": q.j, "z": q.k, "w": q.w}},
        "shaft_length": len * 0.8,
        "shaft_diameter": 0.006,
        "head_length": len * 0.2,
        "head_diameter": 0.015,
        "color": c,
    })
}

fn scene_of_cycle(g: &Geometry, c: &CycleSample) -> Value {
    let t = c.row.t;
    let mut spheres = vec![sphere(&c.p_r, 2.0 * g.r, color(0.2, 0.5, 1.0, 0.12))];
    if let Some(p) = &c.p_sb {
        spheres.push(sphere(p, 0.02, color(1.0, 0.1, 0.1, 1.0)));
    }
    if let Some(p) = &c.p_gd {
        spheres.push(sphere(p, 0.02, color(0.1, 0.9, 0.2, 1.0)));
    }
    let arrows = match (&c.p_gd, &c.n_c) {
        (Some(p), Some(n)) => vec![arrow(p, n, 0.1, color(1.0, 0.8, 0.0, 1.0))],
        _ => vec![],
    };
    json!({"deletions": [], "entities": [entity(t, "controller", spheres, vec![], arrows)]})
}

fn scene_of_frame(t: f64, stem_lines: &[(Vec3, Vec3)]) -> Value {
    let pts: Vec<Value> = stem_lines
        .iter()
        .flat_map(|(a, b)| [v3(a), v3(b)])
        .collect();
    let line = json!({
        "type": 2,
        "pose": IDENTITY_POSE(),
        "thickness": 0.006,
        "scale_invariant": false,
        "points": pts,
        "color": color(1.0, 0.2, 0.6, 1.0),
        "colors": [],
        "indices": [],
    });
    json!({"deletions": [], "entities": [entity(t, "stem_lines", vec![], vec![line], vec![])]})
}

fn telemetry(c: &CycleSample) -> Value {
    let r = &c.row;
    let f = |v: Option<f64>| v.filter(|x| x.is_finite());
    let mut m = serde_json::Map::new();
    m.insert("t_s".into(), json!(r.t));
    m.insert("phase".into(), json!(r.phase));
    m.insert("distance_m".into(), json!(r.distance));
    m.insert("theta_deg".into(), json!(r.theta.to_degrees()));
    m.insert("stem_points".into(), json!(r.stem_points));
    m.insert("position_error_m".into(), json!(f(r.position_error)));
    m.insert(
        "alignment_deg".into(),
        json!(f(r.alignment.map(f64::to_degrees))),
    );
    m.insert("force_n".into(), json!(f(r.force)));
    for (i, v) in r.qd_c.iter().enumerate() {
        m.insert(format!("qd_c{}", i + 1), json!(v));
    }
    for (i, v) in r.qd_g.iter().enumerate() {
        m.insert(format!("qd_g{}", i + 1), json!(v));
    }
    m.insert("min_arm_clearance_m".into(), json!(f(r.min_arm_clearance)));
    m.insert(
        "min_cell_clearance_m".into(),
        json!(f(r.min_cell_clearance)),
    );
    m.insert("clearance_damped".into(), json!(r.clearance_damped));
    Value::Object(m)
}

struct Channels {
    cloud: u16,
    tf: u16,
    scene: u16,
    telemetry: u16,
}

/// The MCAP file being written (on the writer thread).
struct McapFile {
    w: mcap::Writer<BufWriter<std::fs::File>>,
    ch: Channels,
    seq: u32,
    stats: WriteStats,
    geo: Geometry,
}

impl McapFile {
    fn create(tmp: &Path, geo: Geometry) -> Result<Self> {
        if let Some(dir) = tmp.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
        }
        let f = std::fs::File::create(tmp)
            .with_context(|| format!("cannot create {}", tmp.display()))?;
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .library(concat!("precut ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(f))
            .context("MCAP header")?;
        let mut channel = |topic: &str, name: &str, schema: String| -> Result<u16> {
            let s = w
                .add_schema(name, "jsonschema", schema.as_bytes())
                .context("MCAP schema")?;
            w.add_channel(s, topic, "json", &BTreeMap::new())
                .context("MCAP channel")
        };
        let ch = Channels {
            cloud: channel(
                "/precut/cloud",
                "foxglove.PointCloud",
                schemas::point_cloud(),
            )?,
            tf: channel(
                "/tf",
                "foxglove.FrameTransforms",
                schemas::frame_transforms(),
            )?,
            scene: channel(
                "/precut/scene",
                "foxglove.SceneUpdate",
                schemas::scene_update(),
            )?,
            telemetry: channel(
                "/precut/telemetry",
                "precut.Telemetry",
                schemas::telemetry(),
            )?,
        };
        Ok(McapFile {
            w,
            ch,
            seq: 0,
            stats: WriteStats::default(),
            geo,
        })
    }

    fn put(&mut self, channel: u16, t: f64, v: &Value) -> Result<()> {
        let data = serde_json::to_vec(v).context("JSON")?;
        self.seq = self.seq.wrapping_add(1);
        let time = ns(t);
        self.w
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: channel,
                    sequence: self.seq,
                    log_time: time,
                    publish_time: time,
                },
                &data,
            )
            .context("MCAP message")
    }

    fn event(&mut self, e: &Event) -> Result<()> {
        match e {
            Event::Frame {
                t,
                points,
                stem_lines,
            } => {
                self.put(self.ch.cloud, *t, &point_cloud(*t, points))?;
                self.stats.clouds += 1;
                self.put(self.ch.scene, *t, &scene_of_frame(*t, stem_lines))?;
                self.stats.scenes += 1;
            }
            Event::Cycle(c) => {
                let t = c.row.t;
                self.put(self.ch.telemetry, t, &telemetry(c))?;
                self.stats.telemetry += 1;
                if self.stats.telemetry % TF_EVERY == 1 {
                    let geo = self.geo;
                    self.put(self.ch.tf, t, &frame_transforms(&geo, c))?;
                    self.stats.transforms += 1;
                    self.put(self.ch.scene, t, &scene_of_cycle(&geo, c))?;
                    self.stats.scenes += 1;
                }
            }
        }
        Ok(())
    }

    fn metadata(&mut self, name: &str, kv: BTreeMap<String, String>) -> Result<()> {
        self.w
            .write_metadata(&mcap::records::Metadata {
                name: name.into(),
                metadata: kv,
            })
            .context("MCAP metadata")
    }
}

/// The producer's end: events go to the writer thread; [`McapSink::finish`] completes the
/// file.
pub struct McapSink {
    tx: Option<std::sync::mpsc::SyncSender<Event>>,
    meta_tx: std::sync::mpsc::Sender<(String, BTreeMap<String, String>)>,
    writer: WriterThread,
}

/// A writer thread and its file: written as `tmp`, moved to `path` once complete. Dropped
/// before [`WriterThread::finish`] (an error elsewhere), it waits for the thread and leaves no
/// partial file; the owner first tells the thread to stop.
pub(crate) struct WriterThread {
    join: Option<std::thread::JoinHandle<Result<WriteStats>>>,
    tmp: PathBuf,
    path: PathBuf,
}

impl WriterThread {
    pub(crate) fn new(
        join: std::thread::JoinHandle<Result<WriteStats>>,
        tmp: PathBuf,
        path: &Path,
    ) -> Self {
        WriterThread {
            join: Some(join),
            tmp,
            path: path.to_path_buf(),
        }
    }

    /// Waits for the thread (told to stop by its owner) and moves the complete file into
    /// place, with its size in `bytes`; on the thread's error removes the partial file.
    pub(crate) fn finish(&mut self) -> Result<WriteStats> {
        let r = match self.join.take().map(|j| j.join()) {
            Some(Ok(r)) => r,
            _ => Err(anyhow::anyhow!("the MCAP writer thread panicked")),
        };
        match r {
            Ok(mut stats) => {
                std::fs::rename(&self.tmp, &self.path)
                    .with_context(|| format!("cannot write {}", self.path.display()))?;
                stats.bytes = std::fs::metadata(&self.path).map(|m| m.len()).unwrap_or(0);
                Ok(stats)
            }
            Err(e) => {
                let _ = std::fs::remove_file(&self.tmp);
                Err(e.context(format!("writing {}", self.path.display())))
            }
        }
    }
}

impl Drop for WriterThread {
    fn drop(&mut self) {
        if let Some(j) = self.join.take() {
            let _ = j.join();
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

impl McapSink {
    /// Starts the writer thread on `path` (written as `path.tmp` until finished).
    pub fn create(path: &Path, geo: Geometry) -> Result<Self> {
        let tmp = {
            let mut s = path.as_os_str().to_owned();
            s.push(".tmp");
            PathBuf::from(s)
        };
        let mut file = McapFile::create(&tmp, geo)?;
        let (tx, rx) = std::sync::mpsc::sync_channel::<Event>(QUEUE_CAP);
        let (meta_tx, meta_rx) = std::sync::mpsc::channel::<(String, BTreeMap<String, String>)>();
        let join = std::thread::Builder::new()
            .name("precut mcap".into())
            .spawn(move || -> Result<WriteStats> {
                let mut busy = std::time::Duration::ZERO;
                while let Ok(e) = rx.recv() {
                    let t0 = std::time::Instant::now();
                    file.event(&e)?;
                    busy += t0.elapsed();
                }
                let t0 = std::time::Instant::now();
                while let Ok((name, kv)) = meta_rx.try_recv() {
                    file.metadata(&name, kv)?;
                }
                let mut stats = file.stats;
                let mut w = file.w;
                w.finish().context("MCAP summary")?;
                let inner = w.into_inner();
                let f = inner
                    .into_inner()
                    .map_err(|e| e.into_error())
                    .context("MCAP flush")?;
                f.sync_all().context("MCAP sync")?;
                busy += t0.elapsed();
                stats.busy_s = busy.as_secs_f64();
                Ok(stats)
            })
            .context("cannot start the MCAP writer thread")?;
        Ok(McapSink {
            tx: Some(tx),
            meta_tx,
            writer: WriterThread::new(join, tmp, path),
        })
    }

    /// Hands one event to the writer, waiting while the queue is full. `false`: the writer
    /// has stopped (its error comes from [`McapSink::finish`]).
    pub fn send(&self, e: Event) -> bool {
        self.tx.as_ref().is_some_and(|tx| tx.send(e).is_ok())
    }

    /// A metadata record (`name`, key → value) written when the file is finished.
    pub fn metadata(&self, name: &str, kv: BTreeMap<String, String>) {
        let _ = self.meta_tx.send((name.to_string(), kv));
    }

    /// Closes the queue, waits for the writer, and moves the complete file into place.
    pub fn finish(mut self) -> Result<WriteStats> {
        self.tx = None;
        self.writer.finish()
    }
}

impl Drop for McapSink {
    fn drop(&mut self) {
        // Not finished (an error elsewhere): stop the writer; `writer` then waits for it and
        // leaves no partial file.
        self.tx = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc4648_vectors() {
        for (i, o) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(i.as_bytes()), o);
        }
    }
}
