//! The RealSense topic layout on top of the two containers.
//!
//! ROS1 `.bag` (librealsense file versions 2–4):
//! - `/file_version` (`std_msgs/UInt32`);
//! - `/device_0/sensor_S/<Stream>_K/info` (`realsense_msgs/StreamInfo`: fps, encoding);
//! - `…/info/camera_info` (`sensor_msgs/CameraInfo`: K[0]=fx, K[2]=ppx, K[4]=fy, K[5]=ppy,
//!   D, the distortion model's librealsense name; an unknown name means "None", as in
//!   librealsense);
//! - `…/tf/<group>` (`geometry_msgs/Transform`: the stream's pose relative to the group's
//!   reference, quaternion stored with negated w — see [`Extrinsics::from_ros_transform`]);
//! - `…/image/data` (`sensor_msgs/Image`; from file version 4 the body carries a trailing
//!   `float32` depth-units value after `data`, which stock ROS decoders reject — librealsense
//!   marks such bodies with `header.frame_id = "1"`, older ones have `"0"`);
//! - `/device_0/sensor_S/option/Depth Units/value` (`std_msgs/Float32`; spelled
//!   `Depth_Units` from version 4): the depth units when the image carries none.
//!
//! ROS2 `.db3` (librealsense ≥ 2.58): the same prefixes, CDR bodies; stream info, camera info,
//! extrinsics (`…/tf/ref_N`), options and frame metadata are `std_msgs/msg/String`s of
//! `key=value;…`; depth is `sensor_msgs/msg/CompressedImage` `"16UC1; compressedDepth png"`
//! (a 12-byte header, then a 16-bit grayscale PNG) on `…/image/data/compressedDepth`, color
//! a PNG on `…/image/data/compressed`.
//!
//! Reading takes two passes over the file: [`read_info`] collects the static description and
//! counts frames (skipping image bodies); [`for_each_frame`] decodes the images in playback
//! order, one at a time, so memory stays at one chunk plus one frame pair.

use super::bag::{self, BagMessage};
use super::db3::{self, Db3Message};
use super::error::CameraError;
use super::mcap_in::{self, McapMessage};
use super::wire::{Cursor, WireError};
use super::{Distortion, Extrinsics, Intrinsics};
use serde::Serialize;
use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

/// The file's container.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Container {
    /// ROS1 bag 2.0.
    Rosbag1,
    /// rosbag2 SQLite.
    Rosbag2Sqlite,
    /// MCAP (ROS 2 since Iron; CDR messages).
    Mcap,
}

/// Identifies a stream: `/device_0/sensor_<sensor>/<kind>_<index>`.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Serialize)]
pub struct StreamKey {
    /// Sensor number.
    pub sensor: u32,
    /// Stream type as written in the topic (`Depth`, `Color`, `Infrared`, …).
    pub kind: String,
    /// Stream index.
    pub index: u32,
}

impl std::fmt::Display for StreamKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "sensor_{}/{}_{}", self.sensor, self.kind, self.index)
    }
}

/// What the recording says about one stream.
#[derive(Debug, Clone, Serialize)]
pub struct StreamInfo {
    /// Which stream.
    #[serde(flatten)]
    pub key: StreamKey,
    /// Pixel encoding as recorded (`mono16`, `rgb8`, `Z16`, …).
    pub encoding: Option<String>,
    /// Frame rate [Hz].
    pub fps: Option<u32>,
    /// Intrinsics.
    pub intrinsics: Option<Intrinsics>,
    /// Number of image messages.
    pub frames: u64,
    /// Extrinsics group and pose (`tf/<group>`).
    #[serde(skip)]
    pub tf: Option<(String, Extrinsics)>,
}

/// The static description of a recording.
#[derive(Debug, Clone, Serialize)]
pub struct RecordingInfo {
    /// Container.
    pub container: Container,
    /// librealsense file version (`/file_version`).
    pub file_version: Option<u32>,
    /// Distinct chunk compressions (ROS1 `.bag` and MCAP; "" is a stored MCAP chunk).
    pub chunk_compressions: Vec<String>,
    /// Every stream found.
    pub streams: Vec<StreamInfo>,
    /// Depth units of the depth sensor's option topic [m per unit], if recorded.
    pub depth_units_option: Option<f32>,
    /// Depth units of the first depth frame [m per unit] (what its points use).
    pub depth_units: Option<f32>,
    /// Depth → color extrinsics, when both streams and their poses are recorded.
    pub depth_to_color: Option<Extrinsics>,
    /// Things that are legal but worth a word (e.g. non-zero distortion the point cloud
    /// ignores, an unknown distortion name).
    pub warnings: Vec<String>,
    /// The topics read, for a recording in the `realsense-ros` layout (absent for the
    /// librealsense layout, whose topics are fixed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ros_topics: Option<RosTopics>,
}

/// `--depth-topic` / `--color-topic`: which image topics of a `realsense-ros` recording to
/// read instead of the ones picked by message type and encoding.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TopicChoice {
    /// The depth image topic (`sensor_msgs/msg/Image`, 16UC1).
    pub depth: Option<String>,
    /// The color image topic (`sensor_msgs/msg/Image`, rgb8/bgr8/rgba8/bgra8).
    pub color: Option<String>,
}

/// The topics of a `realsense-ros` recording that precut reads.
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct RosTopics {
    /// Depth images.
    pub depth: String,
    /// Their `sensor_msgs/msg/CameraInfo`.
    pub depth_info: String,
    /// Color images, if any.
    pub color: Option<String>,
    /// Their `sensor_msgs/msg/CameraInfo`.
    pub color_info: Option<String>,
}

impl RecordingInfo {
    /// The first depth stream.
    pub fn depth(&self) -> Option<&StreamInfo> {
        self.streams.iter().find(|s| s.key.kind == "Depth")
    }
    /// The first color stream.
    pub fn color(&self) -> Option<&StreamInfo> {
        self.streams.iter().find(|s| s.key.kind == "Color")
    }
}

/// A z16 depth image.
#[derive(Debug, Clone)]
pub struct DepthFrame {
    /// Capture stamp [ns].
    pub time_ns: u64,
    /// Width [px].
    pub width: u32,
    /// Height [px].
    pub height: u32,
    /// Row-major depth [units].
    pub data: Vec<u16>,
    /// Depth units of this frame [m per unit].
    pub depth_units: f32,
}

/// An RGB8 color image.
#[derive(Debug, Clone)]
pub struct ColorFrame {
    /// Capture stamp [ns].
    pub time_ns: u64,
    /// Width [px].
    pub width: u32,
    /// Height [px].
    pub height: u32,
    /// Row-major RGB triples.
    pub rgb: Vec<u8>,
}

/// Which container `path` holds, by its magic bytes.
pub fn detect(path: &Path) -> Result<Container, CameraError> {
    let mut f = std::fs::File::open(path).map_err(|e| CameraError::io(path, e))?;
    let mut head = [0u8; 16];
    let mut n = 0;
    while n < head.len() {
        let k = f
            .read(&mut head[n..])
            .map_err(|e| CameraError::io(path, e))?;
        if k == 0 {
            break;
        }
        n += k;
    }
    let head = &head[..n];
    if head.starts_with(bag::MAGIC) {
        Ok(Container::Rosbag1)
    } else if head == db3::MAGIC {
        Ok(Container::Rosbag2Sqlite)
    } else if head.starts_with(mcap_in::MAGIC) {
        Ok(Container::Mcap)
    } else {
        Err(CameraError::WrongMagic {
            found: String::from_utf8_lossy(head).into_owned(),
        })
    }
}

/// A topic split into the RealSense layout.
#[derive(Debug, PartialEq)]
enum Topic<'a> {
    FileVersion,
    StreamInfo(StreamKey),
    CameraInfo(StreamKey),
    Tf(StreamKey, &'a str),
    Image(StreamKey),
    Metadata(StreamKey),
    Option(u32, &'a str),
    Other,
}

fn parse_topic(topic: &str) -> Topic<'_> {
    if topic == "/file_version" {
        return Topic::FileVersion;
    }
    let parts: Vec<&str> = topic.split('/').collect();
    // ["", "device_0", "sensor_N", ...]
    if parts.len() < 4 || !parts[0].is_empty() || parts[1] != "device_0" {
        return Topic::Other;
    }
    let Some(sensor) = parts[2]
        .strip_prefix("sensor_")
        .and_then(|s| s.parse::<u32>().ok())
    else {
        return Topic::Other;
    };
    if parts[3] == "option" {
        return match parts.get(4..) {
            Some([name, "value"]) => Topic::Option(sensor, name),
            _ => Topic::Other,
        };
    }
    let Some((kind, index)) = parts[3].rsplit_once('_') else {
        return Topic::Other;
    };
    let Ok(index) = index.parse::<u32>() else {
        return Topic::Other;
    };
    if kind.is_empty() {
        return Topic::Other;
    }
    let key = StreamKey {
        sensor,
        kind: kind.to_string(),
        index,
    };
    match &parts[4..] {
        ["info"] => Topic::StreamInfo(key),
        ["info", "camera_info"] | ["camera_info"] => Topic::CameraInfo(key),
        ["tf", group] => Topic::Tf(key, group),
        ["image", "data"]
        | ["image", "data", "compressedDepth"]
        | ["image", "data", "compressed"] => Topic::Image(key),
        ["image", "metadata"] => Topic::Metadata(key),
        _ => Topic::Other,
    }
}

fn is_depth_units(name: &str) -> bool {
    name == "Depth Units" || name == "Depth_Units"
}

/// One message of either container, as the interpreters see it.
struct Msg<'a> {
    topic: &'a str,
    msg_type: &'a str,
    data: &'a [u8],
    at: String,
    container: Container,
}

impl Msg<'_> {
    fn bad(&self, e: impl std::fmt::Display) -> CameraError {
        CameraError::BadMessage {
            topic: self.topic.to_string(),
            at: self.at.clone(),
            detail: e.to_string(),
        }
    }
    fn cursor(&self) -> Result<Cursor<'_>, CameraError> {
        match self.container {
            Container::Rosbag1 => Ok(Cursor::ros1(self.data)),
            Container::Rosbag2Sqlite | Container::Mcap => {
                Cursor::cdr(self.data).map_err(|e| self.bad(e))
            }
        }
    }
    /// Whether the body is librealsense ≥ 2.58's `key=value;…` string rather than the typed
    /// message of a ROS1 bag (or of a ROS1 bag converted to ROS 2 by `rosbags-convert`).
    fn is_kv(&self) -> bool {
        self.container != Container::Rosbag1 && self.msg_type == "std_msgs/msg/String"
    }
    /// A `std_msgs/String` body.
    fn string(&self) -> Result<String, CameraError> {
        self.cursor()?.string("data").map_err(|e| self.bad(e))
    }
    /// `key=value;key=value` of a db3 string message.
    fn kv(&self) -> Result<BTreeMap<String, String>, CameraError> {
        let s = self.string()?;
        Ok(s.split(';')
            .filter(|p| !p.is_empty())
            .filter_map(|p| p.split_once('='))
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect())
    }
}

fn visit_any(
    path: &Path,
    container: Container,
    mut f: impl FnMut(&Msg<'_>) -> Result<(), CameraError>,
) -> Result<Vec<String>, CameraError> {
    match container {
        Container::Rosbag1 => {
            let s = bag::read_bag(path, |m: &BagMessage<'_>| {
                f(&Msg {
                    topic: m.topic,
                    msg_type: m.msg_type,
                    data: m.data,
                    at: m.at(),
                    container,
                })
            })?;
            let mut c = s.chunk_compressions;
            c.sort();
            c.dedup();
            Ok(c)
        }
        Container::Rosbag2Sqlite => {
            db3::read_db3(path, |m: &Db3Message<'_>| {
                f(&Msg {
                    topic: m.topic,
                    msg_type: m.msg_type,
                    data: m.data,
                    at: m.at(),
                    container,
                })
            })?;
            Ok(Vec::new())
        }
        Container::Mcap => {
            let s = mcap_in::read_mcap(path, |m: &McapMessage<'_>| {
                f(&Msg {
                    topic: m.topic,
                    msg_type: m.msg_type,
                    data: m.data,
                    at: m.at(),
                    container,
                })
            })?;
            Ok(s.chunk_compressions)
        }
    }
}

fn parse_f32(s: &str, what: &str) -> Result<f32, String> {
    let v: f32 = s
        .trim()
        .parse()
        .map_err(|_| format!("{what}: {s:?} is not a number"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("{what}: {s:?} is not finite"))
    }
}

fn parse_list<const N: usize>(s: &str, what: &str) -> Result<[f32; N], String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|x| parse_f32(x, what))
        .collect::<Result<_, _>>()?;
    v.try_into()
        .map_err(|v: Vec<f32>| format!("{what}: {} values, expected {N}", v.len()))
}

fn ros1_camera_info(c: &mut Cursor<'_>) -> Result<(Intrinsics, Option<String>), WireError> {
    c.header()?;
    let height = c.u32("height")?;
    let width = c.u32("width")?;
    let model_name = c.string("distortion_model")?;
    let d = c.f64_array(None, "D")?;
    let k = c.f64_array(Some(9), "K")?;
    let (model, unknown) = match Distortion::from_name(&model_name) {
        Some(m) => (m, None),
        None => (Distortion::None, Some(model_name)),
    };
    let mut coeffs = [0f32; 5];
    for (c, v) in coeffs.iter_mut().zip(d.iter()) {
        *c = *v as f32;
    }
    Ok((
        Intrinsics {
            width,
            height,
            fx: k[0] as f32,
            ppx: k[2] as f32,
            fy: k[4] as f32,
            ppy: k[5] as f32,
            model,
            coeffs,
        },
        unknown,
    ))
}

fn db3_camera_info(kv: &BTreeMap<String, String>) -> Result<(Intrinsics, Option<String>), String> {
    let get = |k: &str| kv.get(k).ok_or_else(|| format!("no '{k}' field"));
    let int = |k: &str| -> Result<u32, String> {
        let s = get(k)?;
        s.trim()
            .parse()
            .map_err(|_| format!("{k}: {s:?} is not a non-negative integer"))
    };
    let model_name = get("model")?.clone();
    let (model, unknown) = match Distortion::from_name(&model_name) {
        Some(m) => (m, None),
        None => (Distortion::None, Some(model_name)),
    };
    Ok((
        Intrinsics {
            width: int("width")?,
            height: int("height")?,
            fx: parse_f32(get("fx")?, "fx")?,
            fy: parse_f32(get("fy")?, "fy")?,
            ppx: parse_f32(get("ppx")?, "ppx")?,
            ppy: parse_f32(get("ppy")?, "ppy")?,
            model,
            coeffs: match kv.get("coeffs") {
                Some(c) => parse_list::<5>(c, "coeffs")?,
                None => [0.0; 5],
            },
        },
        unknown,
    ))
}

fn entry<'a>(
    streams: &'a mut BTreeMap<StreamKey, StreamInfo>,
    key: &StreamKey,
) -> &'a mut StreamInfo {
    streams.entry(key.clone()).or_insert_with(|| StreamInfo {
        key: key.clone(),
        encoding: None,
        fps: None,
        intrinsics: None,
        frames: 0,
        tf: None,
    })
}

/// Pass 1: the static description and frame counts, topics picked by their names
/// (librealsense layout) or their types (`realsense-ros` layout).
pub fn read_info(path: &Path) -> Result<RecordingInfo, CameraError> {
    read_info_with(path, &TopicChoice::default())
}

/// [`read_info`] with the image topics of a `realsense-ros` recording chosen by the user.
pub fn read_info_with(path: &Path, choice: &TopicChoice) -> Result<RecordingInfo, CameraError> {
    let container = detect(path)?;
    let mut ros = ros2::Candidates::default();
    let mut file_version = None;
    let mut streams: BTreeMap<StreamKey, StreamInfo> = BTreeMap::new();
    let mut depth_units_option: Option<(u32, f32)> = None;
    let mut first_depth_units: Option<f32> = None;
    let mut first_metadata_units: Option<f32> = None;
    let mut warnings = Vec::new();
    let compressions = visit_any(path, container, |m| {
        if container == Container::Mcap
            && !m.topic.starts_with("/device_0/")
            && m.topic != "/file_version"
        {
            return ros.take(m);
        }
        match parse_topic(m.topic) {
            Topic::FileVersion => {
                let mut c = m.cursor()?;
                file_version = Some(c.u32("data").map_err(|e| m.bad(e))?);
            }
            Topic::StreamInfo(key) => {
                let s = entry(&mut streams, &key);
                if m.is_kv() {
                    let kv = m.kv()?;
                    s.encoding = kv.get("encoding").cloned();
                    s.fps = kv.get("fps").and_then(|v| v.parse().ok());
                } else {
                    let mut c = m.cursor()?;
                    s.fps = Some(c.u32("fps").map_err(|e| m.bad(e))?);
                    s.encoding = Some(c.string("encoding").map_err(|e| m.bad(e))?);
                }
            }
            Topic::CameraInfo(key) => {
                let parsed = if m.is_kv() {
                    db3_camera_info(&m.kv()?).map_err(|e| m.bad(e))?
                } else {
                    let mut c = m.cursor()?;
                    ros1_camera_info(&mut c).map_err(|e| m.bad(e))?
                };
                let (intr, unknown) = parsed;
                if let Some(name) = unknown {
                    warnings.push(format!(
                        "{key}: unknown distortion model {name:?}, taken as \"None\" (as librealsense does)"
                    ));
                }
                entry(&mut streams, &key).intrinsics = Some(intr);
            }
            Topic::Tf(key, group) => {
                let e = match m.is_kv() {
                    false => {
                        let mut c = m.cursor()?;
                        let mut v = [0f64; 7];
                        for (i, x) in v.iter_mut().enumerate() {
                            *x = c
                                .f64(["t.x", "t.y", "t.z", "q.x", "q.y", "q.z", "q.w"][i])
                                .map_err(|e| m.bad(e))?;
                        }
                        if v.iter().any(|x| !x.is_finite()) {
                            return Err(m.bad("transform is not finite"));
                        }
                        Extrinsics::from_ros_transform([v[0], v[1], v[2]], [v[3], v[4], v[5], v[6]])
                    }
                    true => {
                        let kv = m.kv()?;
                        let r = kv
                            .get("rotation")
                            .ok_or_else(|| m.bad("no 'rotation' field"))?;
                        let t = kv
                            .get("translation")
                            .ok_or_else(|| m.bad("no 'translation' field"))?;
                        Extrinsics {
                            rotation: parse_list::<9>(r, "rotation").map_err(|e| m.bad(e))?,
                            translation: parse_list::<3>(t, "translation").map_err(|e| m.bad(e))?,
                        }
                    }
                };
                entry(&mut streams, &key).tf = Some((group.to_string(), e));
            }
            Topic::Image(key) => {
                let s = entry(&mut streams, &key);
                s.frames += 1;
                if key.kind == "Depth" && s.frames == 1 && container == Container::Rosbag1 {
                    first_depth_units = ros1_image_units(m)?;
                }
            }
            Topic::Metadata(key) => {
                if m.is_kv() && key.kind == "Depth" && first_metadata_units.is_none() {
                    if let Some(u) = m.kv()?.get("depth_units") {
                        first_metadata_units =
                            Some(parse_f32(u, "depth_units").map_err(|e| m.bad(e))?);
                    }
                }
            }
            Topic::Option(sensor, name) if is_depth_units(name) => {
                let v = option_value(m)?;
                if depth_units_option.is_none() {
                    depth_units_option = Some((sensor, v));
                }
            }
            Topic::Option(..) | Topic::Other => {}
        }
        Ok(())
    })?;
    let streams: Vec<StreamInfo> = streams.into_values().collect();
    let option_units = depth_units_option.map(|(_, v)| v);
    let depth_units = first_depth_units.or(option_units).or(first_metadata_units);
    let mut info = RecordingInfo {
        container,
        file_version,
        chunk_compressions: compressions,
        streams,
        depth_units_option: option_units,
        depth_units,
        depth_to_color: None,
        warnings,
        ros_topics: None,
    };
    if info.streams.is_empty() && container == Container::Mcap {
        ros.into_info(&mut info, choice)?;
    } else if choice.depth.is_some() || choice.color.is_some() {
        return Err(CameraError::BadArgument(
            "--depth-topic/--color-topic apply to realsense-ros recordings (MCAP); this recording has the librealsense layout, whose topics are fixed".into(),
        ));
    }
    if let (Some(d), Some(c)) = (info.depth(), info.color()) {
        if let (Some((gd, ed)), Some((gc, ec))) = (&d.tf, &c.tf) {
            if gd == gc {
                // Each stream's tf is its pose relative to the group's reference (maps
                // reference coordinates into the stream's): depth→color = E_c ∘ E_d⁻¹.
                info.depth_to_color = Some(ec.after(&ed.inverse()));
            } else {
                info.warnings.push(format!(
                    "depth and color extrinsics are in different groups ({gd} and {gc})"
                ));
            }
        }
    }
    if let Some(d) = info.depth() {
        if let Some(i) = d.intrinsics {
            if !i.coeffs_zero() && i.model != Distortion::InverseBrownConrady {
                let w = format!(
                    "{}: {} distortion coefficients {:?} are not zero; librealsense's x86 point cloud ignores them, and so does precut",
                    d.key, i.model.name(), i.coeffs
                );
                info.warnings.push(w);
            }
        }
    }
    Ok(info)
}

fn option_value(m: &Msg<'_>) -> Result<f32, CameraError> {
    let v = if m.is_kv() {
        parse_f32(&m.string()?, "value").map_err(|e| m.bad(e))?
    } else {
        m.cursor()?.f32("data").map_err(|e| m.bad(e))?
    };
    if !v.is_finite() {
        return Err(m.bad(format!("option value {v} is not finite")));
    }
    Ok(v)
}

/// The trailing depth units of a ROS1 `sensor_msgs/Image` (file version 4), if any.
fn ros1_image_units(m: &Msg<'_>) -> Result<Option<f32>, CameraError> {
    let img = decode_ros1_image(m)?;
    Ok(img.trailing_units)
}

struct RawImage<'a> {
    stamp_ns: u64,
    width: u32,
    height: u32,
    encoding: String,
    is_bigendian: u8,
    step: u32,
    data: &'a [u8],
    trailing_units: Option<f32>,
}

fn decode_ros1_image<'a>(m: &'a Msg<'a>) -> Result<RawImage<'a>, CameraError> {
    let mut c = m.cursor()?;
    let e = |e: WireError| m.bad(e);
    let (stamp_ns, frame_id) = c.header_with_frame_id().map_err(e)?;
    let height = c.u32("height").map_err(e)?;
    let width = c.u32("width").map_err(e)?;
    let encoding = c.string("encoding").map_err(e)?;
    let is_bigendian = c.u8("is_bigendian").map_err(e)?;
    let step = c.u32("step").map_err(e)?;
    let data = c.byte_seq("data").map_err(e)?;
    // librealsense's rule: header.frame_id "1" (file version 4 on) means a float32
    // depth_units follows `data`; 0 there means "use the option topic".
    let trailing_units = if frame_id == "1" {
        let u = c
            .f32("depth_units (promised by header.frame_id \"1\")")
            .map_err(e)?;
        if !u.is_finite() || u < 0.0 {
            return Err(m.bad(format!("trailing depth_units {u} is not a valid unit")));
        }
        (u != 0.0).then_some(u)
    } else {
        None
    };
    if c.remaining() != 0 {
        return Err(m.bad(format!(
            "{} stray bytes after the image (header.frame_id {frame_id:?})",
            c.remaining()
        )));
    }
    Ok(RawImage {
        stamp_ns,
        width,
        height,
        encoding,
        is_bigendian,
        step,
        data,
        trailing_units,
    })
}

fn decode_cdr_image<'a>(m: &'a Msg<'a>) -> Result<RawImage<'a>, CameraError> {
    let mut c = m.cursor()?;
    let e = |e: WireError| m.bad(e);
    let stamp_ns = c.header().map_err(e)?;
    let height = c.u32("height").map_err(e)?;
    let width = c.u32("width").map_err(e)?;
    let encoding = c.string("encoding").map_err(e)?;
    let is_bigendian = c.u8("is_bigendian").map_err(e)?;
    let step = c.u32("step").map_err(e)?;
    let data = c.byte_seq("data").map_err(e)?;
    Ok(RawImage {
        stamp_ns,
        width,
        height,
        encoding,
        is_bigendian,
        step,
        data,
        trailing_units: None,
    })
}

/// Checks size and stride and returns the rows' bytes (without row padding).
fn packed_rows(m: &Msg<'_>, img: &RawImage<'_>, bpp: u32) -> Result<Vec<u8>, CameraError> {
    let bad = |d: String| CameraError::BadImage {
        topic: m.topic.to_string(),
        at: m.at.clone(),
        detail: d,
    };
    if img.width == 0 || img.height == 0 {
        return Err(bad(format!("zero-size image {}x{}", img.width, img.height)));
    }
    let row = img.width as u64 * bpp as u64;
    if (img.step as u64) < row {
        return Err(bad(format!(
            "step {} is less than width {} x {bpp} bytes",
            img.step, img.width
        )));
    }
    let need = img.step as u64 * (img.height as u64 - 1) + row;
    if (img.data.len() as u64) < need {
        return Err(bad(format!(
            "{} data bytes for a {}x{} image with step {} (needs {need})",
            img.data.len(),
            img.width,
            img.height,
            img.step
        )));
    }
    let mut out = Vec::with_capacity((row * img.height as u64) as usize);
    for y in 0..img.height as usize {
        let s = y * img.step as usize;
        out.extend_from_slice(&img.data[s..s + row as usize]);
    }
    Ok(out)
}

fn image_bad(m: &Msg<'_>, d: String) -> CameraError {
    CameraError::BadImage {
        topic: m.topic.to_string(),
        at: m.at.clone(),
        detail: d,
    }
}

/// PNG → (width, height, samples as u16 per channel, channels).
fn decode_png(m: &Msg<'_>, bytes: &[u8]) -> Result<(u32, u32, Vec<u16>, usize), CameraError> {
    let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
    dec.set_transformations(png::Transformations::EXPAND);
    let mut reader = dec
        .read_info()
        .map_err(|e| image_bad(m, format!("PNG header: {e}")))?;
    let Some(size) = reader.output_buffer_size() else {
        return Err(image_bad(m, "PNG too large".into()));
    };
    let mut buf = vec![0u8; size];
    let fi = reader
        .next_frame(&mut buf)
        .map_err(|e| image_bad(m, format!("PNG data: {e}")))?;
    let (w, h) = (fi.width, fi.height);
    if w == 0 || h == 0 {
        return Err(image_bad(m, format!("zero-size PNG {w}x{h}")));
    }
    let channels = fi.color_type.samples();
    let buf = &buf[..fi.buffer_size()];
    let samples: Vec<u16> = match fi.bit_depth {
        png::BitDepth::Sixteen => buf
            .chunks_exact(2)
            .map(|c| u16::from_be_bytes([c[0], c[1]]))
            .collect(),
        png::BitDepth::Eight => buf.iter().map(|&b| b as u16).collect(),
        d => return Err(image_bad(m, format!("PNG bit depth {d:?} after expansion"))),
    };
    Ok((w, h, samples, channels))
}

fn depth_from_msg(m: &Msg<'_>, units: f32, stream: &StreamInfo) -> Result<DepthFrame, CameraError> {
    let frame = match (m.container, m.msg_type) {
        (_, "sensor_msgs/msg/CompressedImage") => {
            let mut c = m.cursor()?;
            let e = |e: WireError| m.bad(e);
            let time_ns = c.header().map_err(e)?;
            let format = c.string("format").map_err(e)?;
            let data = c.byte_seq("data").map_err(e)?;
            let head = format.split(';').next().unwrap_or("").trim();
            let codec = format.split(';').nth(1).unwrap_or("").trim();
            if !matches!(head, "16UC1" | "mono16")
                || codec != "compressedDepth png" && codec != "compressedDepth"
            {
                return Err(CameraError::UnknownEncoding {
                    topic: m.topic.to_string(),
                    encoding: format,
                });
            }
            let png = data.get(12..).ok_or_else(|| {
                image_bad(
                    m,
                    format!(
                        "compressedDepth data of {} bytes has no 12-byte header",
                        data.len()
                    ),
                )
            })?;
            let (w, h, samples, ch) = decode_png(m, png)?;
            if ch != 1 || samples.len() != (w * h) as usize {
                return Err(image_bad(
                    m,
                    format!("compressedDepth PNG has {ch} channels, expected 1 (16-bit gray)"),
                ));
            }
            DepthFrame {
                time_ns,
                width: w,
                height: h,
                data: samples,
                depth_units: units,
            }
        }
        (Container::Rosbag1, _) | (_, "sensor_msgs/msg/Image") => {
            let img = if m.container == Container::Rosbag1 {
                decode_ros1_image(m)?
            } else {
                decode_cdr_image(m)?
            };
            let enc = img.encoding.as_str();
            if !matches!(enc, "mono16" | "16UC1" | "Z16" | "z16") {
                return Err(CameraError::UnknownEncoding {
                    topic: m.topic.to_string(),
                    encoding: img.encoding.clone(),
                });
            }
            if img.is_bigendian != 0 {
                return Err(CameraError::UnknownEncoding {
                    topic: m.topic.to_string(),
                    encoding: format!("{enc} (big-endian)"),
                });
            }
            let rows = packed_rows(m, &img, 2)?;
            DepthFrame {
                time_ns: img.stamp_ns,
                width: img.width,
                height: img.height,
                data: rows
                    .chunks_exact(2)
                    .map(|c| u16::from_le_bytes([c[0], c[1]]))
                    .collect(),
                depth_units: img.trailing_units.unwrap_or(units),
            }
        }
        (_, other) => {
            return Err(m.bad(format!("depth image of unexpected type {other:?}")));
        }
    };
    check_intrinsics(stream, frame.width, frame.height)?;
    Ok(frame)
}

fn check_intrinsics(stream: &StreamInfo, w: u32, h: u32) -> Result<(), CameraError> {
    let Some(i) = stream.intrinsics else {
        return Err(CameraError::MissingTopic(format!(
            "/device_0/{}/…camera_info (intrinsics of the stream)",
            stream.key
        )));
    };
    if i.width != w || i.height != h {
        return Err(CameraError::IntrinsicsMismatch {
            stream: stream.key.to_string(),
            iw: i.width,
            ih: i.height,
            w,
            h,
        });
    }
    Ok(())
}

fn color_from_msg(m: &Msg<'_>, stream: &StreamInfo) -> Result<ColorFrame, CameraError> {
    let to_rgb = |enc: &str, px: &[u8], n: usize| -> Option<Vec<u8>> {
        let (ch, order): (usize, [usize; 3]) = match enc {
            "rgb8" | "RGB8" => (3, [0, 1, 2]),
            "bgr8" | "BGR8" => (3, [2, 1, 0]),
            "rgba8" | "RGBA8" => (4, [0, 1, 2]),
            "bgra8" | "BGRA8" => (4, [2, 1, 0]),
            _ => return None,
        };
        if px.len() < n * ch {
            return None;
        }
        Some(
            px.chunks_exact(ch)
                .take(n)
                .flat_map(|p| [p[order[0]], p[order[1]], p[order[2]]])
                .collect(),
        )
    };
    let frame = match m.msg_type {
        "sensor_msgs/msg/CompressedImage" => {
            let mut c = m.cursor()?;
            let e = |e: WireError| m.bad(e);
            let time_ns = c.header().map_err(e)?;
            let format = c.string("format").map_err(e)?;
            let data = c.byte_seq("data").map_err(e)?;
            if !format.contains("png") {
                return Err(CameraError::UnknownEncoding {
                    topic: m.topic.to_string(),
                    encoding: format,
                });
            }
            let (w, h, s, ch) = decode_png(m, data)?;
            // The PNG holds true colors whatever the original encoding was.
            let px: Vec<u8> = s.iter().map(|&v| v as u8).collect();
            let rgb = match ch {
                3 => px,
                4 => px
                    .chunks_exact(4)
                    .flat_map(|p| [p[0], p[1], p[2]])
                    .collect(),
                1 => px.iter().flat_map(|&g| [g, g, g]).collect(),
                2 => px
                    .chunks_exact(2)
                    .flat_map(|p| [p[0], p[0], p[0]])
                    .collect(),
                _ => return Err(image_bad(m, format!("PNG with {ch} channels"))),
            };
            ColorFrame {
                time_ns,
                width: w,
                height: h,
                rgb,
            }
        }
        _ => {
            let img = if m.container == Container::Rosbag1 {
                decode_ros1_image(m)?
            } else {
                decode_cdr_image(m)?
            };
            let bpp = match img.encoding.as_str() {
                "rgb8" | "bgr8" | "RGB8" | "BGR8" => 3,
                "rgba8" | "bgra8" | "RGBA8" | "BGRA8" => 4,
                _ => {
                    return Err(CameraError::UnknownEncoding {
                        topic: m.topic.to_string(),
                        encoding: img.encoding.clone(),
                    })
                }
            };
            let rows = packed_rows(m, &img, bpp)?;
            let n = (img.width * img.height) as usize;
            ColorFrame {
                time_ns: img.stamp_ns,
                width: img.width,
                height: img.height,
                rgb: to_rgb(&img.encoding, &rows, n)
                    .ok_or_else(|| image_bad(m, "color conversion".into()))?,
            }
        }
    };
    check_intrinsics(stream, frame.width, frame.height)?;
    Ok(frame)
}

/// Pass 2: calls `f` for every depth frame in playback order, with the latest color frame
/// seen before it when `with_color` (decoding color costs time; without it, color images
/// are skipped).
pub fn for_each_frame(
    path: &Path,
    info: &RecordingInfo,
    with_color: bool,
    mut f: impl FnMut(&DepthFrame, Option<&ColorFrame>) -> Result<(), CameraError>,
) -> Result<u64, CameraError> {
    let depth = info
        .depth()
        .ok_or_else(|| {
            CameraError::MissingTopic(
                "/device_0/sensor_N/Depth_0/image/data (no depth stream)".into(),
            )
        })?
        .clone();
    let color = info.color().cloned();
    if with_color && color.is_none() {
        return Err(CameraError::MissingTopic(
            "/device_0/sensor_N/Color_0/image/data (no color stream to label stems with)".into(),
        ));
    }
    let mut units = info.depth_units_option.or(info.depth_units);
    let mut last_color: Option<ColorFrame> = None;
    let mut count = 0u64;
    visit_any(path, info.container, |m| {
        let topic = match &info.ros_topics {
            Some(r) => ros2::topic(r, m.topic),
            None => parse_topic(m.topic),
        };
        match topic {
            Topic::Image(key) if key == depth.key => {
                let u = match (m.container, units) {
                    (_, Some(u)) => u,
                    (Container::Rosbag1, None) => 0.0, // the image must then carry its own
                    (Container::Rosbag2Sqlite | Container::Mcap, None) => {
                        return Err(CameraError::MissingTopic(format!(
                            "/device_0/sensor_{}/option/Depth_Units/value (depth units)",
                            key.sensor
                        )))
                    }
                };
                let frame = depth_from_msg(m, u, &depth)?;
                if frame.depth_units == 0.0 {
                    return Err(CameraError::MissingTopic(format!(
                        "/device_0/sensor_{}/option/Depth Units/value (depth units: the image carries none)",
                        key.sensor
                    )));
                }
                count += 1;
                f(&frame, last_color.as_ref())?;
            }
            Topic::Image(key) if with_color => {
                if let Some(c) = color.as_ref().filter(|c| c.key == key) {
                    last_color = Some(color_from_msg(m, c)?);
                }
            }
            Topic::Option(sensor, name) if is_depth_units(name) && sensor == depth.key.sensor => {
                units = Some(option_value(m)?);
            }
            _ => {}
        }
        Ok(())
    })?;
    if count == 0 {
        return Err(CameraError::MissingTopic(format!(
            "/device_0/{}/image/data (the depth stream has no frames)",
            depth.key
        )));
    }
    Ok(count)
}

/// The `realsense-ros` layout (the ROS 2 wrapper, recorded with `ros2 bag record`):
/// `sensor_msgs/msg/Image` depth (16UC1, millimetres by REP 118) on `…/depth/image_rect_raw`,
/// color (`rgb8`, …) on `…/color/image_raw`, each with a `sensor_msgs/msg/CameraInfo` on the
/// sibling `…/camera_info`, and the frames' poses on `/tf_static` (`tf2_msgs/msg/TFMessage`).
/// Image topics are picked by type and encoding (preferring the wrapper's names when several
/// match), or named by the user ([`TopicChoice`]). realsense-ros writes every Brown–Conrady
/// model as `plumb_bob`; precut reads that as librealsense's "Brown Conrady" (whose
/// coefficients the x86 point cloud ignores, with the usual warning when they are not zero).
mod ros2 {
    use super::*;

    /// REP 118: a 16UC1 depth image holds millimetres [m per unit].
    pub(super) const DEPTH_UNITS_MM: f32 = 0.001;

    /// The longest `/tf_static` chain followed from a frame to its root: realsense-ros has
    /// three levels (`camera_link` → `camera_depth_frame` → `camera_depth_optical_frame`);
    /// 32 leaves room for a robot's tree above it and stops a cycle.
    const MAX_TF_DEPTH: usize = 32;

    /// Bytes of one CDR `geometry_msgs/msg/TransformStamped` at the least (two empty strings):
    /// a bound on a transform count before reading it.
    const MIN_TRANSFORM_BYTES: usize = 8 + 4 + 1 + 4 + 1 + 7 * 8;

    pub(super) fn depth_key() -> StreamKey {
        StreamKey {
            sensor: 0,
            kind: "Depth".into(),
            index: 0,
        }
    }

    pub(super) fn color_key() -> StreamKey {
        StreamKey {
            sensor: 1,
            kind: "Color".into(),
            index: 0,
        }
    }

    /// How pass 2 sees a topic of a `realsense-ros` recording.
    pub(super) fn topic<'a>(r: &RosTopics, t: &str) -> Topic<'a> {
        if t == r.depth {
            Topic::Image(depth_key())
        } else if r.color.as_deref() == Some(t) {
            Topic::Image(color_key())
        } else {
            Topic::Other
        }
    }

    struct ImageTopic {
        encoding: String,
        frame_id: String,
        frames: u64,
    }

    struct InfoTopic {
        intrinsics: Intrinsics,
        unknown_model: Option<String>,
    }

    /// A `/tf_static` edge: the child's pose in the parent, `p_parent = R(q) p_child + t`.
    struct Edge {
        parent: String,
        t: [f64; 3],
        q: [f64; 4],
    }

    /// What pass 1 collects from the topics outside the librealsense layout.
    #[derive(Default)]
    pub(super) struct Candidates {
        images: BTreeMap<String, ImageTopic>,
        infos: BTreeMap<String, InfoTopic>,
        tf: BTreeMap<String, Edge>,
    }

    fn is_depth(enc: &str) -> bool {
        matches!(enc, "16UC1" | "mono16" | "Z16" | "z16")
    }

    fn is_color(enc: &str) -> bool {
        matches!(
            enc,
            "rgb8" | "bgr8" | "rgba8" | "bgra8" | "RGB8" | "BGR8" | "RGBA8" | "BGRA8"
        )
    }

    impl Candidates {
        pub(super) fn take(&mut self, m: &Msg<'_>) -> Result<(), CameraError> {
            let e = |e: WireError| m.bad(e);
            match m.msg_type {
                "sensor_msgs/msg/Image" => {
                    if let Some(t) = self.images.get_mut(m.topic) {
                        t.frames += 1;
                        return Ok(());
                    }
                    let mut c = m.cursor()?;
                    let (_, frame_id) = c.header_with_frame_id().map_err(e)?;
                    c.u32("height").map_err(e)?;
                    c.u32("width").map_err(e)?;
                    let encoding = c.string("encoding").map_err(e)?;
                    self.images.insert(
                        m.topic.to_string(),
                        ImageTopic {
                            encoding,
                            frame_id,
                            frames: 1,
                        },
                    );
                }
                "sensor_msgs/msg/CameraInfo" if !self.infos.contains_key(m.topic) => {
                    let (mut intrinsics, mut unknown_model) =
                        ros1_camera_info(&mut m.cursor()?).map_err(e)?;
                    match unknown_model.as_deref() {
                        Some("plumb_bob") => {
                            intrinsics.model = Distortion::BrownConrady;
                            unknown_model = None;
                        }
                        Some("equidistant") => {
                            intrinsics.model = Distortion::KannalaBrandt4;
                            unknown_model = None;
                        }
                        _ => {}
                    }
                    self.infos.insert(
                        m.topic.to_string(),
                        InfoTopic {
                            intrinsics,
                            unknown_model,
                        },
                    );
                }
                "tf2_msgs/msg/TFMessage" if m.topic.ends_with("tf_static") => {
                    let mut c = m.cursor()?;
                    let n = c.u32("transforms").map_err(e)? as usize;
                    if n.saturating_mul(MIN_TRANSFORM_BYTES) > c.remaining() {
                        return Err(m.bad(format!(
                            "transforms: {n} do not fit in the {} remaining bytes",
                            c.remaining()
                        )));
                    }
                    for _ in 0..n {
                        let (_, parent) = c.header_with_frame_id().map_err(e)?;
                        let child = c.string("child_frame_id").map_err(e)?;
                        let mut v = [0f64; 7];
                        for (x, name) in v.iter_mut().zip([
                            "translation.x",
                            "translation.y",
                            "translation.z",
                            "rotation.x",
                            "rotation.y",
                            "rotation.z",
                            "rotation.w",
                        ]) {
                            *x = c.f64(name).map_err(e)?;
                        }
                        let norm = (v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]).sqrt();
                        if v.iter().any(|x| !x.is_finite()) || (norm - 1.0).abs() > 1e-3 {
                            return Err(m.bad(format!(
                                "transform {parent} -> {child} is not finite or its quaternion is not unit (norm {norm})"
                            )));
                        }
                        self.tf.insert(
                            child,
                            Edge {
                                parent,
                                t: [v[0], v[1], v[2]],
                                q: [v[3] / norm, v[4] / norm, v[5] / norm, v[6] / norm],
                            },
                        );
                    }
                }
                _ => {}
            }
            Ok(())
        }

        fn pick(
            &self,
            chosen: Option<&str>,
            want: fn(&str) -> bool,
            suffix: &str,
            what: &str,
            flag: &str,
        ) -> Result<Option<String>, CameraError> {
            let all = || self.images.keys().cloned().collect::<Vec<_>>().join(", ");
            if let Some(t) = chosen {
                let Some(img) = self.images.get(t) else {
                    return Err(CameraError::BadArgument(format!(
                        "{flag} {t}: no sensor_msgs/msg/Image topic of that name (image topics: {})",
                        all()
                    )));
                };
                if !want(&img.encoding) {
                    return Err(CameraError::BadArgument(format!(
                        "{flag} {t}: its encoding {:?} is not a {what} encoding",
                        img.encoding
                    )));
                }
                return Ok(Some(t.to_string()));
            }
            let found: Vec<&String> = self
                .images
                .iter()
                .filter(|(_, i)| want(&i.encoding))
                .map(|(t, _)| t)
                .collect();
            let preferred: Vec<&&String> = found.iter().filter(|t| t.ends_with(suffix)).collect();
            match (found.as_slice(), preferred.as_slice()) {
                ([], _) => Ok(None),
                ([one], _) => Ok(Some(one.to_string())),
                (_, [one]) => Ok(Some(one.to_string())),
                (many, _) => Err(CameraError::BadArgument(format!(
                    "several {what} image topics ({}): choose one with {flag}",
                    many.iter()
                        .map(|t| t.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ))),
            }
        }

        fn stream(
            &self,
            image: &str,
            key: StreamKey,
            info: &mut RecordingInfo,
        ) -> Result<String, CameraError> {
            let img = &self.images[image];
            let info_topic = match image.rsplit_once('/') {
                Some((dir, _)) => format!("{dir}/camera_info"),
                None => "camera_info".to_string(),
            };
            let ci = self.infos.get(&info_topic).ok_or_else(|| {
                CameraError::MissingTopic(format!(
                    "{info_topic} (the sensor_msgs/msg/CameraInfo of {image})"
                ))
            })?;
            if let Some(name) = &ci.unknown_model {
                info.warnings.push(format!(
                    "{info_topic}: unknown distortion model {name:?}, taken as \"None\""
                ));
            }
            info.streams.push(StreamInfo {
                key,
                encoding: Some(img.encoding.clone()),
                fps: None,
                intrinsics: Some(ci.intrinsics),
                frames: img.frames,
                tf: None,
            });
            Ok(info_topic)
        }

        /// The pose of `frame` in the root of its `/tf_static` tree: (root, R row-major, t).
        fn in_root(&self, frame: &str) -> Option<(String, [[f64; 3]; 3], [f64; 3])> {
            let mut r = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
            let mut t = [0.0; 3];
            let mut at = frame.to_string();
            for _ in 0..MAX_TF_DEPTH {
                let Some(e) = self.tf.get(&at) else {
                    return Some((at, r, t));
                };
                // T_parent_at ∘ (T_at_frame): R' = R_e R, t' = R_e t + t_e.
                let re = rot(e.q);
                let mut r2 = [[0.0; 3]; 3];
                let mut t2 = e.t;
                for i in 0..3 {
                    for j in 0..3 {
                        r2[i][j] = (0..3).map(|k| re[i][k] * r[k][j]).sum();
                        t2[i] += re[i][j] * t[j];
                    }
                }
                r = r2;
                t = t2;
                at = e.parent.clone();
            }
            None
        }

        pub(super) fn into_info(
            self,
            info: &mut RecordingInfo,
            choice: &TopicChoice,
        ) -> Result<(), CameraError> {
            let depth = self.pick(
                choice.depth.as_deref(),
                is_depth,
                "/depth/image_rect_raw",
                "depth",
                "--depth-topic",
            )?;
            let color = self.pick(
                choice.color.as_deref(),
                is_color,
                "/color/image_raw",
                "color",
                "--color-topic",
            )?;
            let Some(depth) = depth else {
                return Ok(());
            };
            let depth_info = self.stream(&depth, depth_key(), info)?;
            let color_info = match &color {
                Some(c) => Some(self.stream(c, color_key(), info)?),
                None => None,
            };
            info.depth_units = Some(DEPTH_UNITS_MM);
            if let Some(c) = &color {
                let (fd, fc) = (&self.images[&depth].frame_id, &self.images[c].frame_id);
                match (self.in_root(fd), self.in_root(fc)) {
                    (Some((rd, r_d, t_d)), Some((rc, r_c, t_c))) if rd == rc => {
                        // p_c = R_cᵀ (R_d p_d + t_d − t_c)
                        let mut e = Extrinsics::IDENTITY;
                        // Column-major: rotation[j * 3 + i] = (R_cᵀ R_d)[i][j].
                        for (idx, r) in e.rotation.iter_mut().enumerate() {
                            let (j, i) = (idx / 3, idx % 3);
                            *r = (0..3).map(|k| r_c[k][i] * r_d[k][j]).sum::<f64>() as f32;
                        }
                        for (i, t) in e.translation.iter_mut().enumerate() {
                            *t = (0..3)
                                .map(|k| r_c[k][i] * (t_d[k] - t_c[k]))
                                .sum::<f64>() as f32;
                        }
                        info.depth_to_color = Some(e);
                    }
                    _ => info.warnings.push(format!(
                        "no /tf_static path joins {fd:?} (depth) and {fc:?} (color): the depth→color extrinsics are unknown"
                    )),
                }
            }
            info.ros_topics = Some(RosTopics {
                depth,
                depth_info,
                color,
                color_info,
            });
            Ok(())
        }
    }

    use crate::camera::world::rotation_of as rot;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topics_split_into_the_realsense_layout() {
        let k = |s: u32, kind: &str, i: u32| StreamKey {
            sensor: s,
            kind: kind.into(),
            index: i,
        };
        assert_eq!(parse_topic("/file_version"), Topic::FileVersion);
        assert_eq!(
            parse_topic("/device_0/sensor_0/Depth_0/image/data"),
            Topic::Image(k(0, "Depth", 0))
        );
        assert_eq!(
            parse_topic("/device_0/sensor_0/Depth_0/image/data/compressedDepth"),
            Topic::Image(k(0, "Depth", 0))
        );
        assert_eq!(
            parse_topic("/device_0/sensor_1/Color_0/info/camera_info"),
            Topic::CameraInfo(k(1, "Color", 0))
        );
        assert_eq!(
            parse_topic("/device_0/sensor_1/Color_0/tf/0"),
            Topic::Tf(k(1, "Color", 0), "0")
        );
        assert_eq!(
            parse_topic("/device_0/sensor_0/option/Depth Units/value"),
            Topic::Option(0, "Depth Units")
        );
        assert_eq!(
            parse_topic("/device_0/sensor_0/option/Depth Units/description"),
            Topic::Other
        );
        assert_eq!(parse_topic("/device_0/sensor_x/Depth_0/info"), Topic::Other);
        assert_eq!(parse_topic("/device_0/sensor_0/Depth/info"), Topic::Other);
        assert_eq!(parse_topic(""), Topic::Other);
    }

    #[test]
    fn extrinsics_compose_and_invert() {
        let a = Extrinsics::from_ros_transform(
            [0.1, -0.2, 0.3],
            [0.1, 0.2, -0.3, 0.927_361_849_549_570_4],
        );
        let id = a.after(&a.inverse());
        for (x, y) in id.rotation.iter().zip(Extrinsics::IDENTITY.rotation.iter()) {
            assert!((x - y).abs() < 1e-6);
        }
        for t in id.translation {
            assert!(t.abs() < 1e-6);
        }
    }

    use crate::camera::testutil::{ros1, temp_file, BagBuilder};

    /// Knobs for a small hand-made v3/v4 bag: a 6x4 depth stream and optional color.
    struct Spec {
        info_wh: (u32, u32),
        image_wh: (u32, u32),
        encoding: &'static str,
        units_option: bool,
        trailing_units: Option<f32>,
        with_depth: bool,
    }

    impl Default for Spec {
        fn default() -> Self {
            Spec {
                info_wh: (6, 4),
                image_wh: (6, 4),
                encoding: "mono16",
                units_option: true,
                trailing_units: None,
                with_depth: true,
            }
        }
    }

    fn bag(s: &Spec) -> Vec<u8> {
        let d = "/device_0/sensor_0/Depth_0";
        let mut b = BagBuilder::default().msg("/file_version", "std_msgs/UInt32", 0, ros1::u32(3));
        if s.with_depth {
            b = b
                .msg(
                    &format!("{d}/info"),
                    "realsense_msgs/StreamInfo",
                    0,
                    ros1::stream_info(30, "mono16"),
                )
                .msg(
                    &format!("{d}/info/camera_info"),
                    "sensor_msgs/CameraInfo",
                    0,
                    ros1::camera_info(
                        s.info_wh.0,
                        s.info_wh.1,
                        5.0,
                        3.0,
                        5.0,
                        2.0,
                        "Brown Conrady",
                    ),
                );
        }
        if s.units_option {
            b = b.msg(
                "/device_0/sensor_0/option/Depth Units/value",
                "std_msgs/Float32",
                0,
                ros1::f32(0.001),
            );
        }
        if s.with_depth {
            let (w, h) = s.image_wh;
            let px: Vec<u8> = (0..w * h)
                .flat_map(|k| ((k as u16) * 100 + 1).to_le_bytes())
                .collect();
            b = b.msg(
                &format!("{d}/image/data"),
                "sensor_msgs/Image",
                1_000,
                ros1::image(w, h, s.encoding, 2, &px, s.trailing_units),
            );
        }
        b.build()
    }

    /// A bag's depth units (1 mm) and the 6x4 camera info of `/device_0/sensor_0/Depth_0`, for the
    /// tests that add the images.
    fn depth_units_and_6x4_info() -> BagBuilder {
        let d = "/device_0/sensor_0/Depth_0";
        BagBuilder::default()
            .msg(
                "/device_0/sensor_0/option/Depth Units/value",
                "std_msgs/Float32",
                0,
                ros1::f32(0.001),
            )
            .msg(
                &format!("{d}/info/camera_info"),
                "sensor_msgs/CameraInfo",
                0,
                ros1::camera_info(6, 4, 5.0, 3.0, 5.0, 2.0, "Brown Conrady"),
            )
    }

    /// A bag of [`depth_units_and_6x4_info`] and one depth image message of bytes `img`.
    fn with_depth_image(img: Vec<u8>) -> Vec<u8> {
        let topic = "/device_0/sensor_0/Depth_0/image/data";
        depth_units_and_6x4_info()
            .msg(topic, "sensor_msgs/Image", 1, img)
            .build()
    }

    fn convert(bytes: &[u8]) -> Result<Vec<DepthFrame>, CameraError> {
        let p = temp_file("bag", bytes);
        let info = read_info(&p)?;
        let mut frames = Vec::new();
        for_each_frame(&p, &info, false, |d, _| {
            frames.push(d.clone());
            Ok(())
        })?;
        Ok(frames)
    }

    #[test]
    fn a_hand_made_bag_reads() {
        let f = convert(&bag(&Spec::default())).unwrap();
        assert_eq!(f.len(), 1);
        assert_eq!((f[0].width, f[0].height, f[0].depth_units), (6, 4, 0.001));
        assert_eq!(f[0].data[5], 501);
        // Version-4 style: the image carries its own units and wins over the option.
        let f = convert(&bag(&Spec {
            trailing_units: Some(0.0005),
            ..Spec::default()
        }))
        .unwrap();
        assert_eq!(f[0].depth_units, 0.0005);
    }

    #[test]
    fn zero_size_images_are_rejected() {
        let e = convert(&bag(&Spec {
            image_wh: (0, 4),
            info_wh: (0, 4),
            ..Spec::default()
        }))
        .unwrap_err();
        assert!(e.to_string().contains("zero-size image 0x4"), "{e}");
    }

    #[test]
    fn unknown_encodings_are_named() {
        let e = convert(&bag(&Spec {
            encoding: "yuv422",
            ..Spec::default()
        }))
        .unwrap_err();
        assert!(
            e.to_string().contains("unsupported encoding \"yuv422\""),
            "{e}"
        );
    }

    #[test]
    fn intrinsics_that_do_not_match_the_image_are_named() {
        let e = convert(&bag(&Spec {
            info_wh: (8, 4),
            ..Spec::default()
        }))
        .unwrap_err();
        assert!(
            e.to_string()
                .contains("intrinsics of sensor_0/Depth_0 are 8x4 but its image is 6x4"),
            "{e}"
        );
    }

    #[test]
    fn missing_topics_are_named() {
        let e = convert(&bag(&Spec {
            units_option: false,
            ..Spec::default()
        }))
        .unwrap_err();
        assert!(
            e.to_string()
                .contains("missing topic: /device_0/sensor_0/option/Depth Units/value"),
            "{e}"
        );
        let e = convert(&bag(&Spec {
            with_depth: false,
            ..Spec::default()
        }))
        .unwrap_err();
        assert!(
            e.to_string().contains("missing topic") && e.to_string().contains("no depth stream"),
            "{e}"
        );
    }

    #[test]
    fn images_with_stray_trailing_bytes_are_rejected() {
        let mut img = ros1::image(6, 4, "mono16", 2, &[1u8; 48], None);
        img.extend_from_slice(&[0, 0]);
        let e = convert(&with_depth_image(img)).unwrap_err();
        assert!(
            e.to_string().contains("2 stray bytes after the image"),
            "{e}"
        );
    }

    #[test]
    fn short_image_data_is_rejected() {
        let img = ros1::image(6, 4, "mono16", 2, &[1u8; 40], None);
        let e = convert(&with_depth_image(img)).unwrap_err();
        assert!(
            e.to_string().contains("40 data bytes for a 6x4 image"),
            "{e}"
        );
    }

    /// Seeded mutations of a whole hand-made bag through both passes: never a panic.
    #[test]
    fn fuzz_mutated_recordings_never_panic() {
        let mut rng = crate::camera::testutil::XorShift(0xdead_beef_1234_5678);
        let base = bag(&Spec::default());
        let dir_file = temp_file("fuzz", &base);
        for _ in 0..500 {
            let mut b = base.clone();
            crate::camera::testutil::mutate(&mut rng, &mut b);
            std::fs::write(&dir_file, &b).unwrap();
            let r = read_info(&dir_file)
                .and_then(|info| for_each_frame(&dir_file, &info, false, |_, _| Ok(())));
            if let Err(e) = r {
                assert!(!e.to_string().is_empty());
            }
        }
    }

    /// A bgr8 color stream: converted to RGB, paired with the depth frame after it, and an
    /// unknown distortion name is taken as "None" with a warning.
    #[test]
    fn bgr8_color_pairs_with_depth_and_unknown_models_warn() {
        let d = "/device_0/sensor_0/Depth_0";
        let c = "/device_0/sensor_1/Color_0";
        let depth: Vec<u8> = [1000u16; 24].iter().flat_map(|v| v.to_le_bytes()).collect();
        let bgr: Vec<u8> = (0..12).flat_map(|_| [10u8, 20, 200]).collect();
        let b = depth_units_and_6x4_info()
            .msg(
                &format!("{c}/info/camera_info"),
                "sensor_msgs/CameraInfo",
                0,
                ros1::camera_info(4, 3, 4.0, 2.0, 4.0, 1.5, "Plumb Bob"),
            )
            .msg(
                &format!("{d}/tf/0"),
                "geometry_msgs/Transform",
                0,
                ros1::transform([0.0; 3], [0.0, 0.0, 0.0, 1.0]),
            )
            .msg(
                &format!("{c}/tf/0"),
                "geometry_msgs/Transform",
                0,
                ros1::transform([0.01, 0.0, 0.0], [0.0, 0.0, 0.0, -1.0]),
            )
            .msg(
                &format!("{c}/image/data"),
                "sensor_msgs/Image",
                1,
                ros1::image(4, 3, "bgr8", 3, &bgr, None),
            )
            .msg(
                &format!("{d}/image/data"),
                "sensor_msgs/Image",
                2,
                ros1::image(6, 4, "mono16", 2, &depth, None),
            )
            .build();
        let p = temp_file("color", &b);
        let info = read_info(&p).unwrap();
        assert!(
            info.warnings
                .iter()
                .any(|w| w.contains("unknown distortion model \"Plumb Bob\"")),
            "{:?}",
            info.warnings
        );
        assert_eq!(
            info.color().unwrap().intrinsics.unwrap().model,
            Distortion::None
        );
        let e = info.depth_to_color.unwrap();
        assert_eq!(e.translation, [0.01, 0.0, 0.0]);
        let mut seen = 0;
        for_each_frame(&p, &info, true, |_, color| {
            let color = color.expect("the color frame came first");
            assert_eq!((color.width, color.height), (4, 3));
            assert_eq!(&color.rgb[..3], &[200, 20, 10]);
            seen += 1;
            Ok(())
        })
        .unwrap();
        assert_eq!(seen, 1);
    }

    mod db3_inputs {
        use super::*;
        use crate::camera::testutil::ros2::{compressed, db3, png, string_msg};

        const D: &str = "/device_0/sensor_0/Depth_0";

        fn messages(
            camera_info: &str,
            units: bool,
            image: Vec<u8>,
        ) -> Vec<(&'static str, &'static str, i64, Vec<u8>)> {
            let s = "std_msgs/msg/String";
            let leak = |x: String| -> &'static str { Box::leak(x.into_boxed_str()) };
            let mut v = vec![
                (
                    leak(format!("{D}/info")),
                    s,
                    0,
                    string_msg("encoding=Z16;fps=30"),
                ),
                (
                    leak(format!("{D}/camera_info")),
                    s,
                    0,
                    string_msg(camera_info),
                ),
            ];
            if units {
                v.push((
                    "/device_0/sensor_0/option/Depth_Units/value",
                    s,
                    0,
                    string_msg("0.001000"),
                ));
            }
            v.push((
                leak(format!("{D}/image/data/compressedDepth")),
                "sensor_msgs/msg/CompressedImage",
                5,
                image,
            ));
            v
        }

        const INFO: &str =
            "width=6;height=4;fx=5;ppx=3;fy=5;ppy=2;model=Brown Conrady;coeffs=0,0,0,0,0";

        fn depth_png(w: u32, h: u32) -> Vec<u8> {
            let mut d = vec![0u8; 12];
            d.extend(png(w, h, false));
            compressed("16UC1; compressedDepth png", &d)
        }

        fn run(
            msgs: &[(&str, &str, i64, Vec<u8>)],
            format: &str,
        ) -> Result<Vec<DepthFrame>, CameraError> {
            let p = temp_file("db3", b"");
            db3(&p, msgs, format);
            let info = read_info(&p)?;
            let mut frames = Vec::new();
            for_each_frame(&p, &info, false, |d, _| {
                frames.push(d.clone());
                Ok(())
            })?;
            Ok(frames)
        }

        fn err(msgs: &[(&str, &str, i64, Vec<u8>)]) -> String {
            run(msgs, "cdr").unwrap_err().to_string()
        }

        #[test]
        fn a_hand_made_db3_reads() {
            let f = run(&messages(INFO, true, depth_png(6, 4)), "cdr").unwrap();
            assert_eq!(f.len(), 1);
            assert_eq!((f[0].width, f[0].height, f[0].depth_units), (6, 4, 0.001));
            // 16-bit PNG samples are big-endian: bytes (1, 2) -> 0x0102.
            assert_eq!(f[0].data[0], 0x0102);
        }

        #[test]
        fn bad_db3_inputs_are_named() {
            let e = err(&messages(
                INFO,
                true,
                compressed("16UC1; compressedDepth rvl", &[0; 40]),
            ));
            assert!(
                e.contains("unsupported encoding \"16UC1; compressedDepth rvl\""),
                "{e}"
            );
            let e = err(&messages(
                INFO,
                true,
                compressed("16UC1; compressedDepth png", &[0; 8]),
            ));
            assert!(e.contains("no 12-byte header"), "{e}");
            let e = err(&messages(
                INFO,
                true,
                compressed("16UC1; compressedDepth png", &[7; 64]),
            ));
            assert!(e.contains("PNG header"), "{e}");
            let mut rgb = vec![0u8; 12];
            rgb.extend(png(6, 4, true));
            let e = err(&messages(
                INFO,
                true,
                compressed("16UC1; compressedDepth png", &rgb),
            ));
            assert!(e.contains("3 channels, expected 1"), "{e}");
            let e = err(&messages(INFO, true, depth_png(8, 4)));
            assert!(e.contains("are 6x4 but its image is 8x4"), "{e}");
            let e = err(&messages(INFO, false, depth_png(6, 4)));
            assert!(
                e.contains("missing topic: /device_0/sensor_0/option/Depth_Units/value"),
                "{e}"
            );
            let e = err(&messages(
                &INFO.replace("fx=5", "fx=abc"),
                true,
                depth_png(6, 4),
            ));
            assert!(e.contains("fx: \"abc\" is not a number"), "{e}");
            let e = err(&messages(
                &INFO.replace("width=6;", ""),
                true,
                depth_png(6, 4),
            ));
            assert!(e.contains("no 'width' field"), "{e}");
            let mut be = depth_png(6, 4);
            be[1] = 0;
            let e = err(&messages(INFO, true, be));
            assert!(e.contains("big-endian CDR"), "{e}");
            let e = run(&messages(INFO, true, depth_png(6, 4)), "json")
                .unwrap_err()
                .to_string();
            assert!(e.contains("serialization format \"json\""), "{e}");
            let p = temp_file("empty-db", b"");
            let c = rusqlite::Connection::open(&p).unwrap();
            c.execute_batch("CREATE TABLE topics(id INTEGER);").unwrap();
            drop(c);
            let e = read_info(&p).unwrap_err().to_string();
            assert!(e.contains("no table 'messages'"), "{e}");
        }
    }

    mod mcap_tests {
        use super::*;
        use crate::camera::testutil::ros2::{compressed, mcap, png, string_msg, Cdr, McapStyle};

        const D: &str = "/device_0/sensor_0/Depth_0";

        fn styles() -> Vec<McapStyle> {
            let mut v = Vec::new();
            for compression in [
                None,
                Some(::mcap::Compression::Zstd),
                Some(::mcap::Compression::Lz4),
            ] {
                for summary in [true, false] {
                    v.push(McapStyle {
                        compression,
                        summary,
                        encoding: "cdr",
                    });
                }
            }
            v
        }

        fn frames_of(
            msgs: &[(&str, &str, i64, Vec<u8>)],
            style: McapStyle,
            choice: &TopicChoice,
        ) -> Result<(RecordingInfo, Vec<DepthFrame>), CameraError> {
            let p = temp_file("mcap", b"");
            mcap(&p, msgs, style);
            let info = read_info_with(&p, choice)?;
            let mut frames = Vec::new();
            for_each_frame(&p, &info, info.color().is_some(), |d, _| {
                frames.push(d.clone());
                Ok(())
            })?;
            Ok((info, frames))
        }

        fn librealsense_kv() -> Vec<(&'static str, &'static str, i64, Vec<u8>)> {
            let s = "std_msgs/msg/String";
            let mut depth = vec![0u8; 12];
            depth.extend(png(6, 4, false));
            vec![
                ("/device_0/sensor_0/Depth_0/info", s, 0, string_msg("encoding=Z16;fps=30")),
                (
                    "/device_0/sensor_0/Depth_0/camera_info",
                    s,
                    0,
                    string_msg("width=6;height=4;fx=5;ppx=3;fy=5;ppy=2;model=Brown Conrady;coeffs=0,0,0,0,0"),
                ),
                ("/device_0/sensor_0/option/Depth_Units/value", s, 0, string_msg("0.001000")),
                (
                    "/device_0/sensor_0/Depth_0/image/data/compressedDepth",
                    "sensor_msgs/msg/CompressedImage",
                    5,
                    compressed("16UC1; compressedDepth png", &depth),
                ),
            ]
        }

        #[test]
        fn the_librealsense_layout_reads_in_every_chunk_style() {
            let _ = D;
            for style in styles() {
                let (info, f) =
                    frames_of(&librealsense_kv(), style, &TopicChoice::default()).unwrap();
                assert_eq!(info.container, Container::Mcap);
                assert!(info.ros_topics.is_none());
                assert_eq!(f.len(), 1);
                assert_eq!((f[0].width, f[0].height, f[0].depth_units), (6, 4, 0.001));
                assert_eq!(f[0].data[0], 0x0102);
            }
        }

        fn image(frame: &str, enc: &str, w: u32, h: u32, bpp: u32, fill: u8) -> Vec<u8> {
            let data: Vec<u8> = (0..w * h * bpp).map(|k| (k as u8) ^ fill).collect();
            Cdr::new()
                .header_at(1, frame)
                .u32(h)
                .u32(w)
                .string(enc)
                .u8(0)
                .u32(w * bpp)
                .bytes(&data)
                .0
        }

        fn camera_info(frame: &str, w: u32, h: u32) -> Vec<u8> {
            let mut c = Cdr::new()
                .header_at(1, frame)
                .u32(h)
                .u32(w)
                .string("plumb_bob")
                .u32(5);
            for _ in 0..5 {
                c = c.f64(0.0);
            }
            for v in [5.0, 0.0, 3.0, 0.0, 5.0, 2.0, 0.0, 0.0, 1.0] {
                c = c.f64(v);
            }
            for _ in 0..21 {
                c = c.f64(0.0);
            }
            c.u32(0).u32(0).u32(0).u32(0).u32(0).u32(0).u8(0).0
        }

        /// (parent, child, translation, quaternion x y z w)
        fn tf_static(edges: &[(&str, &str, [f64; 3], [f64; 4])]) -> Vec<u8> {
            let mut c = Cdr::new().u32(edges.len() as u32);
            for (parent, child, t, q) in edges {
                c = c.header_at(0, parent).string(child);
                for v in t.iter().chain(q.iter()) {
                    c = c.f64(*v);
                }
            }
            c.0
        }

        fn realsense_ros() -> Vec<(&'static str, &'static str, i64, Vec<u8>)> {
            let img = "sensor_msgs/msg/Image";
            let ci = "sensor_msgs/msg/CameraInfo";
            let h = std::f64::consts::FRAC_1_SQRT_2;
            vec![
                (
                    "/tf_static",
                    "tf2_msgs/msg/TFMessage",
                    0,
                    tf_static(&[
                        ("link", "depth_optical", [0.0; 3], [0.0, 0.0, 0.0, 1.0]),
                        ("link", "color_body", [0.0, 0.015, 0.0], [0.0, 0.0, h, h]),
                        ("color_body", "color_optical", [0.0; 3], [0.0, 0.0, -h, h]),
                    ]),
                ),
                (
                    "/cam/depth/camera_info",
                    ci,
                    1,
                    camera_info("depth_optical", 6, 4),
                ),
                (
                    "/cam/color/camera_info",
                    ci,
                    1,
                    camera_info("color_optical", 6, 4),
                ),
                (
                    "/cam/aligned_depth_to_color/camera_info",
                    ci,
                    1,
                    camera_info("color_optical", 6, 4),
                ),
                (
                    "/cam/color/image_raw",
                    img,
                    2,
                    image("color_optical", "rgb8", 6, 4, 3, 0),
                ),
                (
                    "/cam/depth/image_rect_raw",
                    img,
                    3,
                    image("depth_optical", "16UC1", 6, 4, 2, 0),
                ),
                (
                    "/cam/aligned_depth_to_color/image_raw",
                    img,
                    3,
                    image("color_optical", "16UC1", 6, 4, 2, 0x55),
                ),
                (
                    "/cam/depth/image_rect_raw",
                    img,
                    4,
                    image("depth_optical", "16UC1", 6, 4, 2, 1),
                ),
            ]
        }

        #[test]
        fn the_realsense_ros_layout_is_picked_by_type() {
            for style in styles() {
                let (info, f) =
                    frames_of(&realsense_ros(), style, &TopicChoice::default()).unwrap();
                let t = info.ros_topics.clone().unwrap();
                assert_eq!(t.depth, "/cam/depth/image_rect_raw");
                assert_eq!(t.depth_info, "/cam/depth/camera_info");
                assert_eq!(t.color.as_deref(), Some("/cam/color/image_raw"));
                assert_eq!(info.depth().unwrap().frames, 2);
                assert_eq!(
                    info.depth().unwrap().intrinsics.unwrap().model,
                    Distortion::BrownConrady
                );
                assert_eq!(info.depth_units, Some(0.001));
                assert_eq!(f.len(), 2);
                assert_eq!(f[0].data[..2], [0x0100, 0x0302]);
                assert_eq!(f[1].data[0], u16::from_le_bytes([1, 0]));
                // color_optical = color_body rotated back: identity orientation at y = 0.015 in
                // `link`, like depth_optical at the origin: p_c = p_d − (0, 0.015, 0).
                let e = info.depth_to_color.unwrap();
                for (a, b) in e.rotation.iter().zip(Extrinsics::IDENTITY.rotation.iter()) {
                    assert!((a - b).abs() < 1e-6, "{:?}", e);
                }
                assert!((e.translation[1] - -0.015).abs() < 1e-7, "{:?}", e);
                assert!(e.translation[0].abs() < 1e-7 && e.translation[2].abs() < 1e-7);
            }
        }

        #[test]
        fn depth_and_color_topics_can_be_chosen_and_bad_choices_are_named() {
            let style = styles()[0];
            let choice = TopicChoice {
                depth: Some("/cam/aligned_depth_to_color/image_raw".into()),
                color: None,
            };
            let (info, f) = frames_of(&realsense_ros(), style, &choice).unwrap();
            assert_eq!(
                info.ros_topics.unwrap().depth_info,
                "/cam/aligned_depth_to_color/camera_info"
            );
            assert_eq!(f.len(), 1);
            assert_eq!(f[0].data[0], u16::from_le_bytes([0x55, 0x54]));
            let e = |c: TopicChoice| {
                frames_of(&realsense_ros(), style, &c)
                    .unwrap_err()
                    .to_string()
            };
            let m = e(TopicChoice {
                depth: Some("/nope".into()),
                color: None,
            });
            assert!(
                m.contains("--depth-topic /nope: no sensor_msgs/msg/Image topic")
                    && m.contains("/cam/color/image_raw"),
                "{m}"
            );
            let m = e(TopicChoice {
                depth: Some("/cam/color/image_raw".into()),
                color: None,
            });
            assert!(
                m.contains("encoding \"rgb8\" is not a depth encoding"),
                "{m}"
            );
            // Two depth topics, neither with the wrapper's name: the user must choose.
            let msgs: Vec<_> = realsense_ros()
                .into_iter()
                .map(|(t, ty, s, d)| {
                    (
                        if t == "/cam/depth/image_rect_raw" {
                            "/cam/depth/raw"
                        } else {
                            t
                        },
                        ty,
                        s,
                        d,
                    )
                })
                .collect();
            let m = frames_of(&msgs, style, &TopicChoice::default())
                .unwrap_err()
                .to_string();
            assert!(
                m.contains("several depth image topics") && m.contains("--depth-topic"),
                "{m}"
            );
            // The librealsense layout has fixed topics.
            let m = frames_of(
                &librealsense_kv(),
                style,
                &TopicChoice {
                    depth: Some("/x".into()),
                    color: None,
                },
            )
            .unwrap_err()
            .to_string();
            assert!(m.contains("librealsense layout"), "{m}");
        }

        fn write(style: McapStyle) -> Vec<u8> {
            let p = temp_file("mcap-bytes", b"");
            mcap(&p, &realsense_ros(), style);
            std::fs::read(&p).unwrap()
        }

        fn info_err(bytes: &[u8]) -> String {
            let p = temp_file("mcap-bad", bytes);
            read_info(&p).map(|_| ()).unwrap_err().to_string()
        }

        #[test]
        fn malformed_mcap_files_are_named_with_their_byte_offset() {
            let good = write(styles()[0]);
            let mut bad = good.clone();
            bad[1] = b'X';
            let e = info_err(&bad);
            assert!(e.contains("not a RealSense recording"), "{e}");
            // Truncated in a chunk: the linear scan (no footer) names the offset.
            let e = info_err(&good[..good.len() / 2]);
            assert!(e.contains("truncated at byte"), "{e}");
            // A flipped byte inside an uncompressed chunk: the CRC names the chunk.
            let mut bad = good.clone();
            let at = good.windows(5).position(|w| w == b"16UC1").unwrap();
            bad[at] = b'X';
            let e = info_err(&bad);
            assert!(
                e.contains("chunk at byte") && e.contains("CRC mismatch"),
                "{e}"
            );
            // An unknown compression.
            let lz4 = write(McapStyle {
                compression: Some(::mcap::Compression::Lz4),
                summary: false,
                encoding: "cdr",
            });
            let mut bad = lz4.clone();
            let at = lz4.windows(7).position(|w| w == b"\x03\0\0\0lz4").unwrap();
            bad[at + 6] = b'9';
            let e = info_err(&bad);
            assert!(
                e.contains("chunk at byte") && e.contains("compression \"lz9\""),
                "{e}"
            );
            // A channel that is not CDR.
            let json = write(McapStyle {
                compression: None,
                summary: true,
                encoding: "json",
            });
            let e = info_err(&json);
            assert!(
                e.contains("unsupported encoding \"json (channel record at byte"),
                "{e}"
            );
        }

        #[test]
        fn fuzz_mutated_mcap_files_never_panic() {
            let base = write(McapStyle {
                compression: Some(::mcap::Compression::Zstd),
                summary: true,
                encoding: "cdr",
            });
            let mut x = 0x2545_f491_4f6c_dd1du64;
            for _ in 0..300 {
                let mut b = base.clone();
                for _ in 0..1 + (x % 4) {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    let i = (x as usize) % b.len();
                    b[i] = (x >> 32) as u8;
                }
                let p = temp_file("mcap-fuzz", &b);
                if let Ok(info) = read_info(&p) {
                    let _ = for_each_frame(&p, &info, info.color().is_some(), |_, _| Ok(()));
                }
            }
        }
    }
}
