//! MCAP reader (what ROS 2 records by default since Iron, and what `rosbags-convert` writes).
//!
//! The record framing (`opcode u8, length u64, body`) is walked here so that every error
//! names the byte offset of the record it is in; the record bodies are parsed by the `mcap`
//! crate ([`mcap::parse_record`]); chunks are checked against their CRC-32 and decompressed
//! (`zstd`, `lz4` frames, or stored) here. Messages are visited in playback order:
//! - when the file has a summary section with chunk indexes, the chunks are visited through
//!   the index, ordered by their first message's log time (then their offset), and the
//!   schemas and channels come from the summary;
//! - otherwise the data section is scanned linearly, in file order.
//!
//! Only CDR-encoded (`cdr`) ROS 2 channels are accepted: a channel of any other message
//! encoding, an unknown chunk compression, a CRC mismatch, a truncated record, a record that
//! does not parse, or a message on a channel that was never declared is an error naming the
//! byte offset. Memory: one record (or one decompressed chunk) at a time.

use super::error::CameraError;
use mcap::records::Record;
use std::collections::BTreeMap;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

/// MCAP's magic, at both ends of the file.
pub const MAGIC: &[u8] = mcap::MAGIC;

/// The longest record precut reads [bytes]: 1 GiB. A D435 z16 frame at 1280×720 is 1.8 MB;
/// a chunk of a few hundred of them stays far below. A length beyond this is taken as a
/// corrupt length field rather than an allocation to attempt.
pub const MAX_RECORD_LEN: u64 = 1 << 30;

/// One stored message.
#[derive(Debug)]
pub struct McapMessage<'a> {
    /// Topic of its channel.
    pub topic: &'a str,
    /// Its schema's name (`sensor_msgs/msg/Image`), "" for a schemaless channel.
    pub msg_type: &'a str,
    /// Log time [ns].
    pub time_ns: u64,
    /// CDR body (4-byte encapsulation header first).
    pub data: &'a [u8],
    /// File offset of the message record, or of the chunk that holds it.
    pub offset: u64,
    /// Offset of the message record inside the decompressed chunk, if chunked.
    pub in_chunk: Option<u64>,
}

impl McapMessage<'_> {
    /// Where the message is, for error messages.
    pub fn at(&self) -> String {
        match self.in_chunk {
            Some(r) => format!(
                "chunk at byte {}, message at byte {r} of its decompressed records",
                self.offset
            ),
            None => format!("byte {}", self.offset),
        }
    }
}

#[derive(Debug, Clone)]
struct ChannelInfo {
    topic: String,
    msg_type: String,
}

fn bad(offset: u64, detail: impl Into<String>) -> CameraError {
    CameraError::BadRecord {
        offset,
        detail: detail.into(),
    }
}

/// The file being read: positioned reads with the offset in every error.
struct Input<'p> {
    file: std::io::BufReader<std::fs::File>,
    len: u64,
    path: &'p Path,
}

impl Input<'_> {
    fn read_at(
        &mut self,
        offset: u64,
        n: u64,
        what: &'static str,
        buf: &mut Vec<u8>,
    ) -> Result<(), CameraError> {
        let available = self.len.saturating_sub(offset);
        if n > available {
            return Err(CameraError::Truncated {
                offset,
                what,
                needed: n,
                available,
            });
        }
        self.file
            .seek(SeekFrom::Start(offset))
            .map_err(|e| CameraError::io(self.path, e))?;
        buf.clear();
        buf.resize(n as usize, 0);
        self.file
            .read_exact(buf)
            .map_err(|e| CameraError::io(self.path, e))
    }

    /// The record header at `offset`: (opcode, body length).
    fn record_head(&mut self, offset: u64) -> Result<(u8, u64), CameraError> {
        let mut h = Vec::with_capacity(9);
        self.read_at(offset, 9, "an MCAP record header", &mut h)?;
        let op = h[0];
        let mut l = [0u8; 8];
        l.copy_from_slice(&h[1..9]);
        let len = u64::from_le_bytes(l);
        if len > MAX_RECORD_LEN {
            return Err(bad(
                offset,
                format!("record (opcode {op:#04x}) claims {len} bytes, more than the {MAX_RECORD_LEN}-byte limit"),
            ));
        }
        Ok((op, len))
    }
}

/// Everything the visitor needs to resolve messages.
#[derive(Default)]
struct Tables {
    schemas: BTreeMap<u16, String>,
    channels: BTreeMap<u16, ChannelInfo>,
}

impl Tables {
    /// Takes a schema or channel record; `Ok(false)` for any other record.
    fn take(&mut self, rec: &Record<'_>, offset: u64) -> Result<bool, CameraError> {
        match rec {
            Record::Schema { header, .. } => {
                self.schemas.insert(header.id, header.name.clone());
                Ok(true)
            }
            Record::Channel(c) => {
                if c.message_encoding != "cdr" {
                    return Err(CameraError::UnknownEncoding {
                        topic: c.topic.clone(),
                        encoding: format!(
                            "{} (channel record at byte {offset}; precut reads ROS 2 \"cdr\" channels)",
                            c.message_encoding
                        ),
                    });
                }
                let msg_type = if c.schema_id == 0 {
                    String::new()
                } else {
                    self.schemas.get(&c.schema_id).cloned().ok_or_else(|| {
                        bad(
                            offset,
                            format!(
                                "channel {:?} refers to schema {}, which is not defined before it",
                                c.topic, c.schema_id
                            ),
                        )
                    })?
                };
                self.channels.insert(
                    c.id,
                    ChannelInfo {
                        topic: c.topic.clone(),
                        msg_type,
                    },
                );
                Ok(true)
            }
            _ => Ok(false),
        }
    }
}

fn parse(op: u8, body: &[u8], offset: u64) -> Result<Record<'_>, CameraError> {
    mcap::parse_record(op, body).map_err(|e| bad(offset, format!("record (opcode {op:#04x}): {e}")))
}

/// Decompresses a chunk's records and checks them against the stored CRC.
fn chunk_records(
    header: &mcap::records::ChunkHeader,
    data: &[u8],
    offset: u64,
) -> Result<Vec<u8>, CameraError> {
    let chunk_bad = |d: String| CameraError::BadChunk { offset, detail: d };
    if header.uncompressed_size > MAX_RECORD_LEN {
        return Err(chunk_bad(format!(
            "uncompressed size {} is more than the {MAX_RECORD_LEN}-byte limit",
            header.uncompressed_size
        )));
    }
    let n = header.uncompressed_size as usize;
    let out = match header.compression.as_str() {
        "" => data.to_vec(),
        "zstd" => {
            let mut out = Vec::with_capacity(n);
            zstd::stream::read::Decoder::new(data)
                .and_then(|d| d.take(n as u64 + 1).read_to_end(&mut out))
                .map_err(|e| chunk_bad(format!("zstd: {e}")))?;
            out
        }
        "lz4" => {
            let mut out = Vec::with_capacity(n);
            lz4::Decoder::new(data)
                .and_then(|d| d.take(n as u64 + 1).read_to_end(&mut out))
                .map_err(|e| chunk_bad(format!("lz4: {e}")))?;
            out
        }
        other => {
            return Err(chunk_bad(format!(
                "compression {other:?}, expected \"zstd\", \"lz4\" or \"\" (none)"
            )))
        }
    };
    if out.len() != n {
        return Err(chunk_bad(format!(
            "decompresses to {} bytes, its header says {n}",
            out.len()
        )));
    }
    // The CRC field is optional: 0 means "not computed".
    if header.uncompressed_crc != 0 {
        let crc = crc32fast::hash(&out);
        if crc != header.uncompressed_crc {
            return Err(chunk_bad(format!(
                "CRC mismatch: stored {:08x}, computed {crc:08x}",
                header.uncompressed_crc
            )));
        }
    }
    Ok(out)
}

/// Walks the records of a decompressed chunk.
fn visit_chunk(
    records: &[u8],
    chunk_offset: u64,
    tables: &mut Tables,
    count: &mut u64,
    visit: &mut dyn FnMut(&McapMessage<'_>) -> Result<(), CameraError>,
) -> Result<(), CameraError> {
    let mut pos = 0usize;
    let chunk_bad = |d: String| CameraError::BadChunk {
        offset: chunk_offset,
        detail: d,
    };
    while pos < records.len() {
        let head = records.get(pos..pos + 9).ok_or_else(|| {
            chunk_bad(format!(
                "record header at byte {pos} of its decompressed records: only {} bytes remain",
                records.len() - pos
            ))
        })?;
        let op = head[0];
        let mut l = [0u8; 8];
        l.copy_from_slice(&head[1..9]);
        let len = u64::from_le_bytes(l);
        let start = pos + 9;
        let body = usize::try_from(len)
            .ok()
            .and_then(|len| records.get(start..start.checked_add(len)?))
            .ok_or_else(|| {
                chunk_bad(format!(
                    "record (opcode {op:#04x}) at byte {pos} of its decompressed records claims {len} bytes, only {} remain",
                    records.len() - start
                ))
            })?;
        let rec = mcap::parse_record(op, body).map_err(|e| {
            chunk_bad(format!(
                "record (opcode {op:#04x}) at byte {pos} of its decompressed records: {e}"
            ))
        })?;
        if !tables.take(&rec, chunk_offset)? {
            if let Record::Message { header, data } = &rec {
                let ch = tables.channels.get(&header.channel_id).ok_or_else(|| {
                    chunk_bad(format!(
                        "message at byte {pos} of its decompressed records is on channel {}, which is not defined before it",
                        header.channel_id
                    ))
                })?;
                *count += 1;
                visit(&McapMessage {
                    topic: &ch.topic,
                    msg_type: &ch.msg_type,
                    time_ns: header.log_time,
                    data,
                    offset: chunk_offset,
                    in_chunk: Some(pos as u64),
                })?;
            }
        }
        pos = start + body.len();
    }
    Ok(())
}

/// The summary section, if the footer points to one: schemas, channels and chunk indexes.
fn read_summary(
    input: &mut Input<'_>,
) -> Result<Option<(Tables, Vec<mcap::records::ChunkIndex>)>, CameraError> {
    // Footer record (9 + 20 bytes) then the closing magic.
    const FOOTER: u64 = 9 + 20;
    let tail = FOOTER + MAGIC.len() as u64;
    if input.len < MAGIC.len() as u64 + tail {
        return Ok(None);
    }
    let at = input.len - tail;
    let mut buf = Vec::new();
    input.read_at(at, tail, "the MCAP footer", &mut buf)?;
    if &buf[FOOTER as usize..] != MAGIC || buf[0] != mcap::records::op::FOOTER {
        return Ok(None);
    }
    let footer = match parse(buf[0], &buf[9..FOOTER as usize], at)? {
        Record::Footer(f) => f,
        _ => return Ok(None),
    };
    if footer.summary_start == 0 {
        return Ok(None);
    }
    if footer.summary_start < MAGIC.len() as u64 || footer.summary_start > at {
        return Err(bad(
            at,
            format!(
                "footer's summary start {} is outside the file's records (8..{at})",
                footer.summary_start
            ),
        ));
    }
    let mut tables = Tables::default();
    let mut index = Vec::new();
    let mut pos = footer.summary_start;
    let end = if footer.summary_offset_start != 0 {
        footer.summary_offset_start.min(at)
    } else {
        at
    };
    while pos < end {
        let (op, len) = input.record_head(pos)?;
        input.read_at(pos + 9, len, "an MCAP summary record", &mut buf)?;
        let rec = parse(op, &buf, pos)?;
        if !tables.take(&rec, pos)? {
            if let Record::ChunkIndex(c) = rec {
                index.push(c);
            }
        }
        pos += 9 + len;
    }
    Ok(Some((tables, index)))
}

/// What a walk over an MCAP file saw.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct McapSummary {
    /// Messages visited.
    pub messages: u64,
    /// Distinct chunk compressions, sorted ("" for stored chunks).
    pub chunk_compressions: Vec<String>,
}

/// Visits every message of the MCAP file at `path` in playback order.
pub fn read_mcap(
    path: &Path,
    mut visit: impl FnMut(&McapMessage<'_>) -> Result<(), CameraError>,
) -> Result<McapSummary, CameraError> {
    let (file, len) = super::open_buffered(path)?;
    let mut input = Input { file, len, path };
    let mut buf = Vec::new();
    input.read_at(0, MAGIC.len() as u64, "the MCAP magic", &mut buf)?;
    if buf != MAGIC {
        return Err(bad(
            0,
            format!("magic {buf:02x?}, expected {MAGIC:02x?} (MCAP)"),
        ));
    }
    let mut count = 0u64;
    let mut comps: Vec<String> = Vec::new();
    let done = |count: u64, mut comps: Vec<String>| {
        comps.sort();
        comps.dedup();
        Ok(McapSummary {
            messages: count,
            chunk_compressions: comps,
        })
    };
    if let Some((mut tables, mut index)) = read_summary(&mut input)? {
        if !index.is_empty() {
            index.sort_by_key(|c| (c.message_start_time, c.chunk_start_offset));
            for ci in &index {
                let at = ci.chunk_start_offset;
                let (op, len) = input.record_head(at)?;
                if op != mcap::records::op::CHUNK {
                    return Err(bad(
                        at,
                        format!("the chunk index points here, but the record has opcode {op:#04x}, not a chunk"),
                    ));
                }
                input.read_at(at + 9, len, "an MCAP chunk", &mut buf)?;
                let Record::Chunk { header, data } = parse(op, &buf, at)? else {
                    return Err(bad(at, "chunk record does not parse as a chunk"));
                };
                let records = chunk_records(&header, &data, at)?;
                comps.push(header.compression.clone());
                visit_chunk(&records, at, &mut tables, &mut count, &mut visit)?;
            }
            return done(count, comps);
        }
    }
    // Linear scan of the data section.
    let mut tables = Tables::default();
    let mut pos = MAGIC.len() as u64;
    loop {
        let (op, len) = input.record_head(pos)?;
        input.read_at(pos + 9, len, "an MCAP record", &mut buf)?;
        let rec = parse(op, &buf, pos)?;
        if !tables.take(&rec, pos)? {
            match rec {
                Record::Chunk { header, data } => {
                    let records = chunk_records(&header, &data, pos)?;
                    comps.push(header.compression.clone());
                    visit_chunk(&records, pos, &mut tables, &mut count, &mut visit)?;
                }
                Record::Message { header, data } => {
                    let ch = tables.channels.get(&header.channel_id).ok_or_else(|| {
                        bad(
                            pos,
                            format!(
                                "message on channel {}, which is not defined before it",
                                header.channel_id
                            ),
                        )
                    })?;
                    count += 1;
                    visit(&McapMessage {
                        topic: &ch.topic,
                        msg_type: &ch.msg_type,
                        time_ns: header.log_time,
                        data: &data,
                        offset: pos,
                        in_chunk: None,
                    })?;
                }
                // The data section ends here; the summary (if any) holds nothing new.
                Record::DataEnd(_) | Record::Footer(_) => break,
                _ => {}
            }
        }
        pos += 9 + len;
    }
    done(count, comps)
}
