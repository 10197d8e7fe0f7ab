//! ROS1 bag format 2.0 reader (what realsense-viewer and librealsense ≤ 2.57 record).
//!
//! A bag is `#ROSBAG V2.0\n` followed by records `u32 header_len, header, u32 data_len, data`;
//! a header is a list of `u32 len, name=value` fields, `op` naming the record type. Messages
//! and their connections live in chunk records (`op=5`), stored `none`, `lz4` (LZ4 frame
//! format) or `bz2`. This reader walks the records in file order — the order librealsense
//! writes them, which is also time order — one chunk in memory at a time, and ignores the
//! index section (it is redundant for a sequential read, and absent from an unclosed bag).
//!
//! Written here rather than taken from the `rosbag` crate: that crate memory-maps the file
//! (a file truncated while mapped faults the process), slices its index section without
//! checking it lies inside the file (a truncated bag panics), and reports no byte offsets.
//!
//! Promise: every length is checked against what remains before anything is allocated or
//! sliced, decompression is bounded by the chunk's declared size, and every failure is a
//! [`CameraError`] naming the byte offset. No input panics.

use super::error::CameraError;
use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

/// The bag's magic line.
pub const MAGIC: &[u8] = b"#ROSBAG V2.0\n";

const OP_MESSAGE_DATA: u8 = 0x02;
const OP_BAG_HEADER: u8 = 0x03;
const OP_INDEX_DATA: u8 = 0x04;
const OP_CHUNK: u8 = 0x05;
const OP_CHUNK_INFO: u8 = 0x06;
const OP_CONNECTION: u8 = 0x07;

/// Largest decompressed chunk accepted [bytes]. librealsense writes chunks of about 1–2 MB;
/// a single 4K RGB frame is 25 MB. The bound stops a forged `size` field from allocating
/// gigabytes.
pub const MAX_CHUNK_SIZE: u64 = 512 << 20;

/// One message as stored: its connection's topic and type, its time, its serialized body.
#[derive(Debug)]
pub struct BagMessage<'a> {
    /// Topic, e.g. `/device_0/sensor_0/Depth_0/image/data`.
    pub topic: &'a str,
    /// ROS type, e.g. `sensor_msgs/Image`.
    pub msg_type: &'a str,
    /// Receive time [ns].
    pub time_ns: u64,
    /// Serialized message (ROS1 wire format, little-endian).
    pub data: &'a [u8],
    /// Byte offset of the message record: inside the file, or for a message inside a
    /// chunk, the chunk's offset (see `in_chunk`).
    pub offset: u64,
    /// Offset of the message within its decompressed chunk, when in one.
    pub in_chunk: Option<u64>,
}

impl BagMessage<'_> {
    /// Where the message is, for error messages.
    pub fn at(&self) -> String {
        match self.in_chunk {
            Some(o) => format!("chunk at byte {}, offset {o}", self.offset),
            None => format!("byte {}", self.offset),
        }
    }
}

/// What the record walk saw besides messages.
#[derive(Debug, Default, Clone)]
pub struct BagSummary {
    /// Compression of each chunk, in order (`none`, `lz4`, `bz2`).
    pub chunk_compressions: Vec<String>,
    /// Number of messages.
    pub messages: u64,
}

#[derive(Debug, Clone)]
struct Connection {
    topic: String,
    msg_type: String,
}

/// Reads the bag at `path` and calls `visit` for every message in file order.
pub fn read_bag(
    path: &Path,
    mut visit: impl FnMut(&BagMessage<'_>) -> Result<(), CameraError>,
) -> Result<BagSummary, CameraError> {
    let (inner, len) = super::open_buffered(path)?;
    let mut r = Reader {
        inner,
        pos: 0,
        len,
        path,
    };
    read_records(&mut r, &mut visit)
}

/// Reads a bag held in memory (tests, fuzzing).
pub fn read_bag_bytes(
    bytes: &[u8],
    mut visit: impl FnMut(&BagMessage<'_>) -> Result<(), CameraError>,
) -> Result<BagSummary, CameraError> {
    let mut r = Reader {
        inner: bytes,
        pos: 0,
        len: bytes.len() as u64,
        path: Path::new("<memory>"),
    };
    read_records(&mut r, &mut visit)
}

struct Reader<'p, R> {
    inner: R,
    pos: u64,
    len: u64,
    path: &'p Path,
}

impl<R: Read> Reader<'_, R> {
    fn remaining(&self) -> u64 {
        self.len.saturating_sub(self.pos)
    }

    fn read_exact_vec(&mut self, n: u64, what: &'static str) -> Result<Vec<u8>, CameraError> {
        if n > self.remaining() {
            return Err(CameraError::Truncated {
                offset: self.pos,
                what,
                needed: n,
                available: self.remaining(),
            });
        }
        let mut v = vec![0u8; n as usize];
        self.inner
            .read_exact(&mut v)
            .map_err(|e| CameraError::io(self.path, e))?;
        self.pos += n;
        Ok(v)
    }

    fn read_u32(&mut self, what: &'static str) -> Result<u32, CameraError> {
        let b = self.read_exact_vec(4, what)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
}

/// A record's header fields, by name.
type Fields<'a> = BTreeMap<&'a str, &'a [u8]>;

fn parse_fields(buf: &[u8], offset: u64) -> Result<Fields<'_>, CameraError> {
    let mut fields = Fields::new();
    let mut p = 0usize;
    while p < buf.len() {
        let Some(lb) = buf.get(p..p + 4) else {
            return Err(bad(offset, format!("header field length cut at {p}")));
        };
        let n = u32::from_le_bytes([lb[0], lb[1], lb[2], lb[3]]) as usize;
        p += 4;
        let Some(field) = buf.get(p..).and_then(|s| s.get(..n)) else {
            return Err(bad(
                offset,
                format!(
                    "header field of {n} bytes at {p} overruns the {}-byte header",
                    buf.len()
                ),
            ));
        };
        p += n;
        let Some(eq) = field.iter().position(|&c| c == b'=') else {
            return Err(bad(offset, "header field without '='".into()));
        };
        let name = std::str::from_utf8(&field[..eq])
            .map_err(|_| bad(offset, "header field name is not UTF-8".into()))?;
        fields.insert(name, &field[eq + 1..]);
    }
    Ok(fields)
}

fn bad(offset: u64, detail: String) -> CameraError {
    CameraError::BadRecord { offset, detail }
}

fn field<'a>(f: &Fields<'a>, name: &str, offset: u64) -> Result<&'a [u8], CameraError> {
    f.get(name)
        .copied()
        .ok_or_else(|| bad(offset, format!("header has no '{name}' field")))
}

fn field_u32(f: &Fields<'_>, name: &str, offset: u64) -> Result<u32, CameraError> {
    let v = field(f, name, offset)?;
    let b: [u8; 4] = v
        .try_into()
        .map_err(|_| bad(offset, format!("'{name}' is {} bytes, expected 4", v.len())))?;
    Ok(u32::from_le_bytes(b))
}

fn field_time(f: &Fields<'_>, name: &str, offset: u64) -> Result<u64, CameraError> {
    let v = field(f, name, offset)?;
    let b: [u8; 8] = v
        .try_into()
        .map_err(|_| bad(offset, format!("'{name}' is {} bytes, expected 8", v.len())))?;
    let sec = u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as u64;
    let nsec = u32::from_le_bytes([b[4], b[5], b[6], b[7]]) as u64;
    Ok(sec * 1_000_000_000 + nsec)
}

fn field_str<'a>(f: &Fields<'a>, name: &str, offset: u64) -> Result<&'a str, CameraError> {
    std::str::from_utf8(field(f, name, offset)?)
        .map_err(|_| bad(offset, format!("'{name}' is not UTF-8")))
}

fn read_records<R: Read>(
    r: &mut Reader<'_, R>,
    visit: &mut impl FnMut(&BagMessage<'_>) -> Result<(), CameraError>,
) -> Result<BagSummary, CameraError> {
    let magic_len = MAGIC.len() as u64;
    let got = r.read_exact_vec(magic_len.min(r.remaining()), "magic")?;
    if got != MAGIC {
        return Err(CameraError::WrongMagic {
            found: String::from_utf8_lossy(&got).into_owned(),
        });
    }
    let mut conns: BTreeMap<u32, Connection> = BTreeMap::new();
    let mut summary = BagSummary::default();
    let mut first = true;
    while r.remaining() > 0 {
        let offset = r.pos;
        let hlen = r.read_u32("record header length")?;
        let header = r.read_exact_vec(hlen as u64, "record header")?;
        let fields = parse_fields(&header, offset)?;
        let op = field(&fields, "op", offset)?;
        let [op] = op else {
            return Err(bad(
                offset,
                format!("'op' is {} bytes, expected 1", op.len()),
            ));
        };
        let op = *op;
        if first && op != OP_BAG_HEADER {
            return Err(bad(
                offset,
                format!("first record has op {op:#04x}, expected the bag header (0x03)"),
            ));
        }
        first = false;
        let dlen = r.read_u32("record data length")?;
        match op {
            OP_CHUNK => {
                let data = r.read_exact_vec(dlen as u64, "chunk data")?;
                let compression = field_str(&fields, "compression", offset)?.to_string();
                let size = field_u32(&fields, "size", offset)? as u64;
                let raw = decompress(&compression, &data, size, offset)?;
                summary.chunk_compressions.push(compression);
                walk_chunk(&raw, offset, &mut conns, &mut summary, visit)?;
            }
            OP_CONNECTION => {
                let data = r.read_exact_vec(dlen as u64, "connection data")?;
                add_connection(&fields, &data, offset, &mut conns)?;
            }
            OP_MESSAGE_DATA => {
                let data = r.read_exact_vec(dlen as u64, "message data")?;
                emit(&fields, &data, offset, None, &conns, &mut summary, visit)?;
            }
            OP_BAG_HEADER | OP_INDEX_DATA | OP_CHUNK_INFO => {
                // Padding, index and chunk info: not needed for a sequential read. Skip
                // them in bounded steps so that a forged length cannot allocate much.
                skip(r, dlen as u64, "record data")?;
            }
            other => return Err(bad(offset, format!("unknown record op {other:#04x}"))),
        }
    }
    if first {
        return Err(CameraError::Truncated {
            offset: r.pos,
            what: "bag header record",
            needed: 8,
            available: 0,
        });
    }
    Ok(summary)
}

fn skip<R: Read>(r: &mut Reader<'_, R>, n: u64, what: &'static str) -> Result<(), CameraError> {
    if n > r.remaining() {
        return Err(CameraError::Truncated {
            offset: r.pos,
            what,
            needed: n,
            available: r.remaining(),
        });
    }
    let copied = std::io::copy(&mut (&mut r.inner).take(n), &mut std::io::sink())
        .map_err(|e| CameraError::io(r.path, e))?;
    r.pos += copied;
    if copied != n {
        return Err(CameraError::Truncated {
            offset: r.pos,
            what,
            needed: n - copied,
            available: 0,
        });
    }
    Ok(())
}

fn decompress(
    compression: &str,
    data: &[u8],
    size: u64,
    offset: u64,
) -> Result<Vec<u8>, CameraError> {
    if size > MAX_CHUNK_SIZE {
        return Err(CameraError::BadChunk {
            offset,
            detail: format!("declared size {size} exceeds the {MAX_CHUNK_SIZE}-byte limit"),
        });
    }
    // LZ4 and bzip2 expand at most a few hundred times: cap the allocation hint so that a
    // forged `size` on a small chunk does not reserve hundreds of megabytes up front.
    let mut out = Vec::with_capacity(size.min(data.len() as u64 * 256 + 4096) as usize);
    let result = match compression {
        "none" => {
            out.extend_from_slice(data);
            Ok(())
        }
        "lz4" => lz4_flex::frame::FrameDecoder::new(data)
            .take(size + 1)
            .read_to_end(&mut out)
            .map(|_| ()),
        "bz2" => bzip2::read::BzDecoder::new(data)
            .take(size + 1)
            .read_to_end(&mut out)
            .map(|_| ()),
        other => {
            return Err(CameraError::BadChunk {
                offset,
                detail: format!("unknown compression {other:?} (expected none, lz4 or bz2)"),
            })
        }
    };
    result.map_err(|e| CameraError::BadChunk {
        offset,
        detail: format!("{compression} data does not decompress: {e}"),
    })?;
    if out.len() as u64 != size {
        return Err(CameraError::BadChunk {
            offset,
            detail: format!(
                "decompresses to {}{} bytes, header says {size}",
                out.len().min(size as usize + 1),
                if out.len() as u64 > size { "+" } else { "" }
            ),
        });
    }
    Ok(out)
}

fn walk_chunk(
    raw: &[u8],
    chunk_offset: u64,
    conns: &mut BTreeMap<u32, Connection>,
    summary: &mut BagSummary,
    visit: &mut impl FnMut(&BagMessage<'_>) -> Result<(), CameraError>,
) -> Result<(), CameraError> {
    let mut p = 0usize;
    let cut = |p: usize, what: &str| CameraError::BadChunk {
        offset: chunk_offset,
        detail: format!("{what} at offset {p} overruns the {}-byte chunk", raw.len()),
    };
    while p < raw.len() {
        let at = p;
        let hlen = read_u32_at(raw, p).ok_or_else(|| cut(p, "record header length"))? as usize;
        p += 4;
        let header = raw
            .get(p..)
            .and_then(|s| s.get(..hlen))
            .ok_or_else(|| cut(p, "record header"))?;
        p += hlen;
        let dlen = read_u32_at(raw, p).ok_or_else(|| cut(p, "record data length"))? as usize;
        p += 4;
        let data = raw
            .get(p..)
            .and_then(|s| s.get(..dlen))
            .ok_or_else(|| cut(p, "record data"))?;
        p += dlen;
        let fields = parse_fields(header, chunk_offset)?;
        let op = field(&fields, "op", chunk_offset)?;
        match op {
            [OP_CONNECTION] => add_connection(&fields, data, chunk_offset, conns)?,
            [OP_MESSAGE_DATA] => emit(
                &fields,
                data,
                chunk_offset,
                Some(at as u64),
                conns,
                summary,
                visit,
            )?,
            _ => {
                return Err(CameraError::BadChunk {
                    offset: chunk_offset,
                    detail: format!("record at offset {at} has op {op:?}, expected 0x02 or 0x07"),
                })
            }
        }
    }
    Ok(())
}

fn read_u32_at(b: &[u8], p: usize) -> Option<u32> {
    let s = b.get(p..)?.get(..4)?;
    Some(u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
}

fn add_connection(
    fields: &Fields<'_>,
    data: &[u8],
    offset: u64,
    conns: &mut BTreeMap<u32, Connection>,
) -> Result<(), CameraError> {
    let id = field_u32(fields, "conn", offset)?;
    let topic = field_str(fields, "topic", offset)?.to_string();
    let inner = parse_fields(data, offset)?;
    let msg_type = field_str(&inner, "type", offset)?.to_string();
    conns.insert(id, Connection { topic, msg_type });
    Ok(())
}

fn emit(
    fields: &Fields<'_>,
    data: &[u8],
    offset: u64,
    in_chunk: Option<u64>,
    conns: &BTreeMap<u32, Connection>,
    summary: &mut BagSummary,
    visit: &mut impl FnMut(&BagMessage<'_>) -> Result<(), CameraError>,
) -> Result<(), CameraError> {
    let id = field_u32(fields, "conn", offset)?;
    let time_ns = field_time(fields, "time", offset)?;
    let conn = conns.get(&id).ok_or_else(|| {
        bad(
            offset,
            format!("message refers to connection {id}, which was not defined before it"),
        )
    })?;
    summary.messages += 1;
    visit(&BagMessage {
        topic: &conn.topic,
        msg_type: &conn.msg_type,
        time_ns,
        data,
        offset,
        in_chunk,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::camera::testutil::record as rec;

    fn tiny_bag(compression: &str) -> Vec<u8> {
        let mut inner_fields = Vec::new();
        let f = b"type=std_msgs/UInt32";
        inner_fields.extend_from_slice(&(f.len() as u32).to_le_bytes());
        inner_fields.extend_from_slice(f);
        let mut chunk = rec(
            &[
                ("op", &[OP_CONNECTION]),
                ("conn", &0u32.to_le_bytes()),
                ("topic", b"/file_version"),
            ],
            &inner_fields,
        );
        let mut t = Vec::new();
        t.extend_from_slice(&1u32.to_le_bytes());
        t.extend_from_slice(&2u32.to_le_bytes());
        chunk.extend(rec(
            &[
                ("op", &[OP_MESSAGE_DATA]),
                ("conn", &0u32.to_le_bytes()),
                ("time", &t),
            ],
            &4u32.to_le_bytes(),
        ));
        let stored = match compression {
            "none" => chunk.clone(),
            "lz4" => {
                let mut enc = lz4_flex::frame::FrameEncoder::new(Vec::new());
                std::io::Write::write_all(&mut enc, &chunk).unwrap();
                enc.finish().unwrap()
            }
            "bz2" => {
                let mut enc =
                    bzip2::write::BzEncoder::new(Vec::new(), bzip2::Compression::default());
                std::io::Write::write_all(&mut enc, &chunk).unwrap();
                enc.finish().unwrap()
            }
            _ => unreachable!(),
        };
        let mut bag = MAGIC.to_vec();
        bag.extend(rec(
            &[
                ("op", &[OP_BAG_HEADER]),
                ("index_pos", &0u64.to_le_bytes()),
                ("conn_count", &1u32.to_le_bytes()),
                ("chunk_count", &1u32.to_le_bytes()),
            ],
            &[b' '; 64],
        ));
        bag.extend(rec(
            &[
                ("op", &[OP_CHUNK]),
                ("compression", compression.as_bytes()),
                ("size", &(chunk.len() as u32).to_le_bytes()),
            ],
            &stored,
        ));
        bag
    }

    #[test]
    fn reads_every_compression() {
        for c in ["none", "lz4", "bz2"] {
            let bag = tiny_bag(c);
            let mut seen = Vec::new();
            let s = read_bag_bytes(&bag, |m| {
                seen.push((m.topic.to_string(), m.time_ns, m.data.to_vec()));
                Ok(())
            })
            .unwrap();
            assert_eq!(s.chunk_compressions, vec![c.to_string()]);
            assert_eq!(
                seen,
                vec![("/file_version".to_string(), 1_000_000_002, vec![4, 0, 0, 0])]
            );
        }
    }

    #[test]
    fn wrong_magic_is_named() {
        let e = read_bag_bytes(b"PK\x03\x04 not a bag at all", |_| Ok(())).unwrap_err();
        assert!(matches!(e, CameraError::WrongMagic { .. }), "{e}");
        let e = read_bag_bytes(b"", |_| Ok(())).unwrap_err();
        assert!(matches!(e, CameraError::WrongMagic { .. }), "{e}");
    }

    #[test]
    fn every_truncation_is_an_error_naming_an_offset() {
        for c in ["none", "lz4", "bz2"] {
            let bag = tiny_bag(c);
            for n in 0..bag.len() {
                match read_bag_bytes(&bag[..n], |_| Ok(())) {
                    Err(e) => {
                        let msg = e.to_string();
                        assert!(
                            msg.contains("byte") || msg.contains("not a RealSense"),
                            "{n}: {msg}"
                        );
                    }
                    // A cut exactly between records leaves a valid bag with fewer messages.
                    Ok(s) => assert_eq!(s.messages, 0, "{n}"),
                }
            }
        }
    }

    #[test]
    fn unknown_compression_is_named() {
        let bag = tiny_bag("none");
        let s = String::from_utf8_lossy(&bag).replace("compression=none", "compression=zstd");
        let e = read_bag_bytes(s.as_bytes(), |_| Ok(())).unwrap_err();
        assert!(
            e.to_string().contains("unknown compression \"zstd\""),
            "{e}"
        );
    }

    /// Seeded byte mutations (flips, overwrites, cuts, length forgeries): never a panic,
    /// always `Ok` or an error with a message.
    #[test]
    fn fuzz_mutated_bags_never_panic() {
        let mut rng = crate::camera::testutil::XorShift(0x9e3779b97f4a7c15);
        for c in ["none", "lz4", "bz2"] {
            let base = tiny_bag(c);
            for _ in 0..3000 {
                let mut b = base.clone();
                crate::camera::testutil::mutate(&mut rng, &mut b);
                if let Err(e) = read_bag_bytes(&b, |_| Ok(())) {
                    assert!(!e.to_string().is_empty());
                }
            }
        }
    }
}
