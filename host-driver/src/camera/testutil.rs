//! Seeded helpers for the readers' fuzz tests.

/// xorshift64* — a tiny seeded generator, so that every fuzz case is reproducible.
pub struct XorShift(pub u64);

impl XorShift {
    pub fn next(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next() % n as u64) as usize
        }
    }
}

/// One random mutation: flip a bit, overwrite a byte, forge a 4-byte length, cut the tail,
/// duplicate or delete a span.
pub fn mutate(rng: &mut XorShift, b: &mut Vec<u8>) {
    if b.is_empty() {
        b.push(rng.next() as u8);
        return;
    }
    let n = 1 + rng.below(4);
    for _ in 0..n {
        let len = b.len().max(1);
        let i = rng.below(len).min(b.len().saturating_sub(1));
        match rng.below(6) {
            0 => b[i] ^= 1 << rng.below(8),
            1 => b[i] = rng.next() as u8,
            2 => {
                let v = match rng.below(4) {
                    0 => u32::MAX,
                    1 => 0,
                    2 => rng.next() as u32,
                    _ => (rng.next() % 4096) as u32,
                };
                for (k, byte) in v.to_le_bytes().iter().enumerate() {
                    if let Some(x) = b.get_mut(i + k) {
                        *x = *byte;
                    }
                }
            }
            3 => b.truncate(i),
            4 => {
                let j = (i + rng.below(64)).min(b.len());
                let span = b[i..j].to_vec();
                b.splice(i..i, span);
            }
            _ => {
                let j = (i + rng.below(64)).min(b.len());
                b.drain(i..j);
            }
        }
        if b.is_empty() {
            return;
        }
    }
}

/// A minimal ROS1 bag writer for the readers' tests: one chunk, `none` compression.
#[derive(Default)]
pub struct BagBuilder {
    conns: Vec<(String, String)>,
    msgs: Vec<(usize, u64, Vec<u8>)>,
}

/// One bag record: its header fields (`name=value`, each length-prefixed) and its data.
pub fn record(fields: &[(&str, &[u8])], data: &[u8]) -> Vec<u8> {
    let mut h = Vec::new();
    for (n, v) in fields {
        let f = [n.as_bytes(), b"=", v].concat();
        h.extend_from_slice(&(f.len() as u32).to_le_bytes());
        h.extend_from_slice(&f);
    }
    let mut out = Vec::new();
    out.extend_from_slice(&(h.len() as u32).to_le_bytes());
    out.extend_from_slice(&h);
    out.extend_from_slice(&(data.len() as u32).to_le_bytes());
    out.extend_from_slice(data);
    out
}

impl BagBuilder {
    pub fn msg(mut self, topic: &str, msg_type: &str, time_ns: u64, data: Vec<u8>) -> Self {
        let id = match self.conns.iter().position(|(t, _)| t == topic) {
            Some(i) => i,
            None => {
                self.conns.push((topic.to_string(), msg_type.to_string()));
                self.conns.len() - 1
            }
        };
        self.msgs.push((id, time_ns, data));
        self
    }

    pub fn build(&self) -> Vec<u8> {
        let mut chunk = Vec::new();
        for (i, (topic, ty)) in self.conns.iter().enumerate() {
            let f = format!("type={ty}");
            let mut inner = (f.len() as u32).to_le_bytes().to_vec();
            inner.extend_from_slice(f.as_bytes());
            chunk.extend(record(
                &[
                    ("op", &[0x07]),
                    ("conn", &(i as u32).to_le_bytes()),
                    ("topic", topic.as_bytes()),
                ],
                &inner,
            ));
        }
        for (id, t, data) in &self.msgs {
            let mut time = ((t / 1_000_000_000) as u32).to_le_bytes().to_vec();
            time.extend_from_slice(&((t % 1_000_000_000) as u32).to_le_bytes());
            chunk.extend(record(
                &[
                    ("op", &[0x02]),
                    ("conn", &(*id as u32).to_le_bytes()),
                    ("time", &time),
                ],
                data,
            ));
        }
        let mut bag = b"#ROSBAG V2.0\n".to_vec();
        bag.extend(record(
            &[
                ("op", &[0x03]),
                ("index_pos", &0u64.to_le_bytes()),
                ("conn_count", &(self.conns.len() as u32).to_le_bytes()),
                ("chunk_count", &1u32.to_le_bytes()),
            ],
            &[b' '; 32],
        ));
        bag.extend(record(
            &[
                ("op", &[0x05]),
                ("compression", b"none"),
                ("size", &(chunk.len() as u32).to_le_bytes()),
            ],
            &chunk,
        ));
        bag
    }
}

/// ROS1 bodies of the RealSense message types.
pub mod ros1 {
    fn string(b: &mut Vec<u8>, s: &str) {
        b.extend_from_slice(&(s.len() as u32).to_le_bytes());
        b.extend_from_slice(s.as_bytes());
    }
    fn header(b: &mut Vec<u8>, frame_id: &str) {
        b.extend_from_slice(&[0; 12]);
        string(b, frame_id);
    }
    pub fn u32(v: u32) -> Vec<u8> {
        v.to_le_bytes().to_vec()
    }
    pub fn f32(v: f32) -> Vec<u8> {
        v.to_le_bytes().to_vec()
    }
    /// `geometry_msgs/Transform`: translation, then quaternion x, y, z, w.
    pub fn transform(t: [f64; 3], q: [f64; 4]) -> Vec<u8> {
        t.iter()
            .chain(q.iter())
            .flat_map(|v| v.to_le_bytes())
            .collect()
    }
    pub fn stream_info(fps: u32, encoding: &str) -> Vec<u8> {
        let mut b = fps.to_le_bytes().to_vec();
        string(&mut b, encoding);
        b.push(1);
        b
    }
    pub fn camera_info(
        w: u32,
        h: u32,
        fx: f64,
        ppx: f64,
        fy: f64,
        ppy: f64,
        model: &str,
    ) -> Vec<u8> {
        let mut b = Vec::new();
        header(&mut b, "0");
        b.extend_from_slice(&h.to_le_bytes());
        b.extend_from_slice(&w.to_le_bytes());
        string(&mut b, model);
        b.extend_from_slice(&5u32.to_le_bytes());
        for _ in 0..5 {
            b.extend_from_slice(&0f64.to_le_bytes());
        }
        let k = [fx, 0.0, ppx, 0.0, fy, ppy, 0.0, 0.0, 1.0];
        for v in k {
            b.extend_from_slice(&v.to_le_bytes());
        }
        for _ in 0..(9 + 12) {
            b.extend_from_slice(&0f64.to_le_bytes());
        }
        b.extend_from_slice(&[0; 8 + 16 + 1]);
        b
    }
    pub fn image(
        w: u32,
        h: u32,
        encoding: &str,
        bpp: u32,
        data: &[u8],
        units: Option<f32>,
    ) -> Vec<u8> {
        let mut b = Vec::new();
        header(&mut b, if units.is_some() { "1" } else { "0" });
        b.extend_from_slice(&h.to_le_bytes());
        b.extend_from_slice(&w.to_le_bytes());
        string(&mut b, encoding);
        b.push(0);
        b.extend_from_slice(&(w * bpp).to_le_bytes());
        b.extend_from_slice(&(data.len() as u32).to_le_bytes());
        b.extend_from_slice(data);
        if let Some(u) = units {
            b.extend_from_slice(&u.to_le_bytes());
        }
        b
    }
}

/// Writes `bytes` to a fresh file under the system temp dir; returns its path.
pub fn temp_file(tag: &str, bytes: &[u8]) -> std::path::PathBuf {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    let dir = std::env::temp_dir().join(format!("precut-camera-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let p = dir.join(format!("{tag}-{}", N.fetch_add(1, Ordering::Relaxed)));
    std::fs::write(&p, bytes).expect("temp file");
    p
}

/// CDR (little-endian) bodies and a rosbag2 `.db3` writer for the readers' tests.
pub mod ros2 {
    /// A CDR body under construction (alignment relative to after the 4-byte header).
    pub struct Cdr(pub Vec<u8>);

    impl Cdr {
        pub fn new() -> Self {
            Cdr(vec![0, 1, 0, 0])
        }
        fn align(&mut self, n: usize) {
            // n is 1, 2, 4 or 8.
            while (self.0.len() - 4) & (n - 1) != 0 {
                self.0.push(0);
            }
        }
        pub fn u32(mut self, v: u32) -> Self {
            self.align(4);
            self.0.extend_from_slice(&v.to_le_bytes());
            self
        }
        pub fn string(mut self, s: &str) -> Self {
            self = self.u32(s.len() as u32 + 1);
            self.0.extend_from_slice(s.as_bytes());
            self.0.push(0);
            self
        }
        pub fn bytes(mut self, b: &[u8]) -> Self {
            self = self.u32(b.len() as u32);
            self.0.extend_from_slice(b);
            self
        }
        pub fn header(self) -> Self {
            self.u32(1).u32(0).string("Depth")
        }
        pub fn u8(mut self, v: u8) -> Self {
            self.0.push(v);
            self
        }
        pub fn f64(mut self, v: f64) -> Self {
            self.align(8);
            self.0.extend_from_slice(&v.to_le_bytes());
            self
        }
        /// `std_msgs/msg/Header` with this stamp and frame.
        pub fn header_at(self, sec: u32, frame: &str) -> Self {
            self.u32(sec).u32(0).string(frame)
        }
    }

    /// How [`mcap`] writes a file.
    #[derive(Clone, Copy)]
    pub struct McapStyle {
        pub compression: Option<mcap::Compression>,
        /// Write the summary section (schemas, channels, chunk indexes, statistics).
        pub summary: bool,
        /// The channels' message encoding.
        pub encoding: &'static str,
    }

    /// Writes an MCAP with the given `(topic, type, log time [ns], CDR body)` messages.
    pub fn mcap(path: &std::path::Path, msgs: &[(&str, &str, i64, Vec<u8>)], style: McapStyle) {
        let f = std::io::BufWriter::new(std::fs::File::create(path).expect("mcap"));
        let mut opts = mcap::WriteOptions::new().compression(style.compression);
        if !style.summary {
            opts = opts
                .emit_summary_records(false)
                .emit_summary_offsets(false)
                .emit_statistics(false)
                .emit_chunk_indexes(false)
                .emit_message_indexes(false)
                .emit_attachment_indexes(false)
                .emit_metadata_indexes(false);
        }
        let mut w = opts.create(f).expect("mcap header");
        let mut channels: Vec<(&str, u16)> = Vec::new();
        for (k, (topic, ty, t, data)) in msgs.iter().enumerate() {
            let id = match channels.iter().find(|c| c.0 == *topic) {
                Some(c) => c.1,
                None => {
                    let s = w.add_schema(ty, "ros2msg", b"").expect("schema");
                    let c = w
                        .add_channel(s, topic, style.encoding, &Default::default())
                        .expect("channel");
                    channels.push((topic, c));
                    c
                }
            };
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: id,
                    sequence: k as u32,
                    log_time: *t as u64,
                    publish_time: *t as u64,
                },
                data,
            )
            .expect("message");
        }
        w.finish().expect("finish");
    }

    pub fn string_msg(s: &str) -> Vec<u8> {
        Cdr::new().string(s).0
    }

    pub fn compressed(format: &str, data: &[u8]) -> Vec<u8> {
        Cdr::new().header().string(format).bytes(data).0
    }

    /// A 16-bit grayscale (or, with `rgb`, 8-bit RGB) PNG.
    pub fn png(w: u32, h: u32, rgb: bool) -> Vec<u8> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, w, h);
            if rgb {
                enc.set_color(png::ColorType::Rgb);
                enc.set_depth(png::BitDepth::Eight);
            } else {
                enc.set_color(png::ColorType::Grayscale);
                enc.set_depth(png::BitDepth::Sixteen);
            }
            let mut wr = enc.write_header().expect("png header");
            let n = (w * h) as usize * if rgb { 3 } else { 2 };
            let data: Vec<u8> = (0..n).map(|k| (k % 7 + 1) as u8).collect();
            wr.write_image_data(&data).expect("png data");
        }
        out
    }

    /// Writes a `.db3` with the given `(topic, type, timestamp, data)` messages.
    pub fn db3(path: &std::path::Path, msgs: &[(&str, &str, i64, Vec<u8>)], format: &str) {
        let _ = std::fs::remove_file(path);
        let c = rusqlite::Connection::open(path).expect("db3");
        c.execute_batch(
            "CREATE TABLE topics(id INTEGER PRIMARY KEY,name TEXT NOT NULL,type TEXT NOT NULL,\
             serialization_format TEXT NOT NULL,offered_qos_profiles TEXT NOT NULL);\
             CREATE TABLE messages(id INTEGER PRIMARY KEY,topic_id INTEGER NOT NULL,\
             timestamp INTEGER NOT NULL, data BLOB NOT NULL);",
        )
        .expect("schema");
        let mut topics: Vec<&str> = Vec::new();
        for (topic, ty, t, data) in msgs {
            let id = match topics.iter().position(|x| x == topic) {
                Some(i) => i + 1,
                None => {
                    topics.push(topic);
                    c.execute(
                        "INSERT INTO topics VALUES (?1, ?2, ?3, ?4, '')",
                        rusqlite::params![topics.len() as i64, topic, ty, format],
                    )
                    .expect("topic");
                    topics.len()
                }
            };
            c.execute(
                "INSERT INTO messages(topic_id, timestamp, data) VALUES (?1, ?2, ?3)",
                rusqlite::params![id as i64, t, data],
            )
            .expect("message");
        }
    }
}
