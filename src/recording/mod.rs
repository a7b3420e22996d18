//! Recordings: the in-memory [`Recording`] (channels as time series, times
//! in integer nanoseconds) and its MCAP form ([`write_mcap`],
//! [`read_mcap`]): JSON messages with a JSON Schema per channel,
//! zstd-compressed chunks, summary with chunk and message indexes, metadata
//! records carrying scenario, vehicle, seed and drivebench version. See
//! `docs/recording-format.md`.
//!
//! The reader validates everything it reads and names file, channel and
//! time in its errors; replay reads recordings through it.

pub mod cdr;
pub mod mapped;
pub mod mcap_reader;
mod mcap_writer;
pub mod message;
pub mod schema;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::util::num::round;
use mcap_writer::{ChunkCompression, McapWriter};
pub use schema::{ChannelSpec, CHANNELS};

/// How a field is encoded in JSON.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldKind {
    /// A number written with a fixed number of decimals (its resolution).
    Number { decimals: u8 },
    /// An integer within `min..=max` (the reader refuses others).
    Integer { min: i64, max: i64 },
    /// true/false, held as 1.0/0.0.
    Bool,
}

/// One field of a channel.
#[derive(Debug, Clone, PartialEq)]
pub struct Field {
    pub name: String,
    pub unit: String,
    pub kind: FieldKind,
}

/// A channel: a fixed-rate time series of rows of fields.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    pub topic: String,
    pub period_ns: i64,
    pub fields: Vec<Field>,
    pub times_ns: Vec<i64>,
    /// Row-major values, `fields.len()` per row.
    pub values: Vec<f64>,
}

const POW10: [f64; 10] = [1.0, 10.0, 100.0, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9];

impl FieldKind {
    /// The value as stored: rounded to the field's resolution, so that
    /// writing and reading give back the same `f64`.
    #[inline]
    pub fn quantise(self, v: f64) -> f64 {
        match self {
            FieldKind::Number { decimals } => {
                let s = POW10[decimals.min(9) as usize];
                round(v * s) / s
            }
            FieldKind::Integer { .. } => round(v),
            FieldKind::Bool => {
                if v != 0.0 {
                    1.0
                } else {
                    0.0
                }
            }
        }
    }
}

impl Channel {
    /// An empty channel of a known topic.
    pub fn from_spec(spec: &ChannelSpec) -> Channel {
        Channel {
            topic: spec.topic.to_string(),
            period_ns: spec.period_ns,
            fields: spec.fields(),
            times_ns: Vec::new(),
            values: Vec::new(),
        }
    }

    /// Appends a row (quantised to each field's resolution).
    #[inline(always)]
    pub fn push(&mut self, t_ns: i64, row: &[f64]) {
        debug_assert_eq!(row.len(), self.fields.len());
        self.times_ns.push(t_ns);
        for (f, &v) in self.fields.iter().zip(row) {
            self.values.push(f.kind.quantise(v));
        }
    }

    pub fn len(&self) -> usize {
        self.times_ns.len()
    }

    pub fn is_empty(&self) -> bool {
        self.times_ns.is_empty()
    }

    /// Row `i`.
    pub fn row(&self, i: usize) -> &[f64] {
        let n = self.fields.len();
        &self.values[i * n..(i + 1) * n]
    }

    /// Index of a field.
    pub fn field_index(&self, name: &str) -> Option<usize> {
        self.fields.iter().position(|f| f.name == name)
    }

    /// One field as a column.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let i = self.field_index(name)?;
        let n = self.fields.len();
        Some(self.values.iter().skip(i).step_by(n).copied().collect())
    }
}

/// A recording in memory.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Recording {
    pub channels: Vec<Channel>,
    /// MCAP metadata records: name → key → value.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
}

/// A time series of one field, for replay.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub times_ns: Vec<i64>,
    pub values: Vec<f64>,
}

impl Recording {
    pub fn channel(&self, topic: &str) -> Option<&Channel> {
        self.channels.iter().find(|c| c.topic == topic)
    }

    /// One field of one channel, or an error naming what is missing.
    pub fn series(&self, topic: &str, field: &str) -> Result<Series, String> {
        let c = self
            .channel(topic)
            .ok_or_else(|| format!("missing channel {topic}"))?;
        let values = c
            .column(field)
            .ok_or_else(|| format!("channel {topic} has no field {field}"))?;
        Ok(Series {
            times_ns: c.times_ns.clone(),
            values,
        })
    }

    /// The 1 ms torque demand, Nm.
    pub fn torque_demand(&self) -> Result<Series, String> {
        self.series(schema::TORQUE_DEMAND, "torque_nm")
    }

    /// The 5 ms Hall motor speed, rpm.
    pub fn hall_speed(&self) -> Result<Series, String> {
        self.series(schema::HALL, "speed_rpm")
    }
}

/// A recording that cannot be written or read. The message names the file
/// and, where it applies, the channel and the time.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {}{}{message}", channel.as_ref().map(|c| format!("channel {c}: ")).unwrap_or_default(), time_ns.map(|t| format!("at t = {:.6} s: ", t as f64 * 1e-9)).unwrap_or_default())]
pub struct RecordingError {
    pub file: PathBuf,
    pub channel: Option<String>,
    pub time_ns: Option<i64>,
    pub message: String,
}

impl RecordingError {
    fn new(file: &Path, message: impl Into<String>) -> Self {
        RecordingError {
            file: file.to_path_buf(),
            channel: None,
            time_ns: None,
            message: message.into(),
        }
    }
    fn at(file: &Path, channel: &str, time_ns: Option<i64>, message: impl Into<String>) -> Self {
        RecordingError {
            file: file.to_path_buf(),
            channel: Some(channel.to_string()),
            time_ns,
            message: message.into(),
        }
    }
}

/// Message encoding and schema encoding used for every channel.
pub const MESSAGE_ENCODING: &str = "json";
pub const SCHEMA_ENCODING: &str = "jsonschema";
/// Metadata record names.
pub const META_RUN: &str = "drivebench.run";
pub const META_SCENARIO: &str = "drivebench.scenario";
pub const META_VEHICLE: &str = "drivebench.vehicle";

/// Writes one number with a fixed number of decimals: the text of
/// `format!("{:.*}", decimals, q)` for the quantised value
/// `q = round(v·10^d)/10^d`, with no "-0.00", built from the integer
/// `n = round(v·10^d)`. The two are the same: `q` is the double nearest
/// n/10^d, far closer than half a unit in the last decimal. (And `n` is
/// also round(q·10^d): below 10^15 the two roundings move q·10^d by less
/// than 0.5, so already quantised values give the same text.)
#[inline]
fn push_fixed(buf: &mut Vec<u8>, kind: FieldKind, decimals: u8, v: f64) {
    let n = round(v * POW10[decimals.min(9) as usize]);
    if decimals > 9 || n.abs() >= 1e15 {
        // outside the exact-integer fast path (never for drivebench's fields)
        let q = kind.quantise(v);
        let q = if q == 0.0 { 0.0 } else { q };
        buf.extend_from_slice(format!("{:.*}", decimals as usize, q).as_bytes());
        return;
    }
    let n = n as i64;
    if n < 0 {
        buf.push(b'-');
    }
    let mut digits = itoa::Buffer::new();
    let d = digits.format(n.unsigned_abs()).as_bytes();
    let dec = decimals as usize;
    if dec == 0 {
        buf.extend_from_slice(d);
    } else if d.len() <= dec {
        buf.extend_from_slice(b"0.");
        buf.resize(buf.len() + dec - d.len(), b'0');
        buf.extend_from_slice(d);
    } else {
        let (int, frac) = d.split_at(d.len() - dec);
        buf.extend_from_slice(int);
        buf.push(b'.');
        buf.extend_from_slice(frac);
    }
}

/// A JSON key (`{"name":` or `,"name":`), padded to a fixed size so that
/// appending it is one fixed-size copy.
struct Key {
    bytes: [u8; KEY_MAX],
    len: usize,
    /// Longer than `KEY_MAX`: the name itself.
    long: Option<Vec<u8>>,
}

const KEY_MAX: usize = 32;

impl Key {
    fn new(text: String) -> Key {
        let mut bytes = [0u8; KEY_MAX];
        let len = text.len();
        if len <= KEY_MAX {
            bytes[..len].copy_from_slice(text.as_bytes());
            Key {
                bytes,
                len,
                long: None,
            }
        } else {
            Key {
                bytes,
                len,
                long: Some(text.into_bytes()),
            }
        }
    }

    #[inline]
    fn append(&self, buf: &mut Vec<u8>) {
        match &self.long {
            None => {
                let end = buf.len() + self.len;
                buf.extend_from_slice(&self.bytes);
                buf.truncate(end);
            }
            Some(b) => buf.extend_from_slice(b),
        }
    }
}

/// The JSON message writer of one channel: the keys built once.
struct JsonEncoder {
    keys: Vec<Key>,
}

impl JsonEncoder {
    fn new_for(fields: &[Field]) -> JsonEncoder {
        let keys = fields
            .iter()
            .enumerate()
            .map(|(k, f)| Key::new(format!("{}\"{}\":", if k == 0 { '{' } else { ',' }, f.name)))
            .collect();
        JsonEncoder { keys }
    }

    /// Appends the message of one row to `buf`.
    fn message(&self, fields: &[Field], row: &[f64], buf: &mut Vec<u8>) -> Result<(), String> {
        if fields.is_empty() {
            buf.push(b'{');
        }
        for ((f, &v), key) in fields.iter().zip(row).zip(&self.keys) {
            if !v.is_finite() {
                return Err(format!("field {} is {v}", f.name));
            }
            key.append(buf);
            match f.kind {
                FieldKind::Number { decimals } => push_fixed(buf, f.kind, decimals, v),
                FieldKind::Integer { .. } => {
                    let mut b = itoa::Buffer::new();
                    buf.extend_from_slice(b.format(round(v) as i64).as_bytes());
                }
                FieldKind::Bool => buf.extend_from_slice(if v != 0.0 { b"true" } else { b"false" }),
            }
        }
        buf.push(b'}');
        Ok(())
    }
}

/// The message encoding of a recording's channels: JSON with a JSON
/// Schema (the default: readable as text), or ROS 2 CDR with a `ros2msg`
/// schema ([`cdr`]: a third of the bytes, several times faster to read).
/// Both are read by Foxglove and the stock MCAP readers, and a recording
/// replays to the same frames in either.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Encoding {
    #[default]
    Json,
    Cdr,
}

impl Encoding {
    /// The MCAP schema encoding, schema name and schema data of a channel.
    fn schema(self, spec: &ChannelSpec) -> (&'static str, String, String) {
        match self {
            Encoding::Json => (
                SCHEMA_ENCODING,
                spec.schema_name.to_string(),
                spec.json_schema(),
            ),
            Encoding::Cdr => (
                cdr::SCHEMA_ENCODING,
                cdr::schema_name(spec),
                cdr::schema_text(spec),
            ),
        }
    }

    /// The MCAP message encoding.
    pub fn message_encoding(self) -> &'static str {
        match self {
            Encoding::Json => MESSAGE_ENCODING,
            Encoding::Cdr => cdr::MESSAGE_ENCODING,
        }
    }
}

/// How the chunks of a written recording are stored: zstd (level
/// [`ZSTD_LEVEL`], the default), as they are (MCAP compression "": no
/// decompression to read them, at two to four times the file size) or as
/// LZ4 frames (MCAP "lz4", as the mcap CLI and ros2 bag write them: larger
/// than zstd's, several times faster to decompress).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Compression {
    #[default]
    Zstd,
    None,
    Lz4,
}

impl Compression {
    fn chunks(self) -> ChunkCompression {
        match self {
            Compression::Zstd => ChunkCompression::Zstd(ZSTD_LEVEL),
            Compression::None => ChunkCompression::None,
            Compression::Lz4 => ChunkCompression::Lz4,
        }
    }
}

/// The message writer of one channel.
enum MessageEncoder {
    Json(JsonEncoder),
    Cdr(cdr::Layout),
}

impl MessageEncoder {
    fn new(encoding: Encoding, fields: &[Field]) -> MessageEncoder {
        match encoding {
            Encoding::Json => MessageEncoder::Json(JsonEncoder::new_for(fields)),
            Encoding::Cdr => MessageEncoder::Cdr(cdr::Layout::new(fields)),
        }
    }

    #[inline]
    fn message(&self, fields: &[Field], row: &[f64], buf: &mut Vec<u8>) -> Result<(), String> {
        match self {
            MessageEncoder::Json(j) => j.message(fields, row, buf),
            MessageEncoder::Cdr(c) => c.encode(fields, row, buf),
        }
    }
}

/// The message reader of one channel.
enum MessageDecoder<'f> {
    Json(message::RowDecoder<'f>),
    Cdr {
        layout: cdr::Layout,
        plan: cdr::Plan,
        fields: &'f [Field],
        wanted: Vec<bool>,
    },
}

impl MessageDecoder<'_> {
    #[inline]
    fn decode_into(&mut self, data: &[u8], row: &mut [f64]) -> Result<(), String> {
        match self {
            MessageDecoder::Json(j) => j.decode_into(data, row),
            MessageDecoder::Cdr {
                layout,
                plan,
                fields,
                wanted,
            } => layout.decode_into(plan, fields, wanted, data, row),
        }
    }
}

/// Writes `rec` to `path` as MCAP: to a temporary file beside it, renamed
/// into place only when complete, so an error never leaves a partial file.
pub fn write_mcap(rec: &Recording, path: &Path) -> Result<(), RecordingError> {
    write_mcap_bytes(&to_mcap_bytes(rec, path)?, path)
}

/// Writes MCAP bytes (from [`to_mcap_bytes`]) to `path` as [`write_mcap`]
/// does: complete or not at all.
pub fn write_mcap_bytes(bytes: &[u8], path: &Path) -> Result<(), RecordingError> {
    crate::util::atomic_file::write_atomic(path, bytes)
        .map_err(|e| RecordingError::new(path, format!("cannot write: {e}")))
}

/// zstd level of the chunks. Level 1 is the fastest positive level; on
/// this JSON it compresses within a few per cent of level 9 (the corpus:
/// 22.5 MB against 21.7 MB) at several times the speed.
pub const ZSTD_LEVEL: i32 = 1;
/// Chunks are closed once their uncompressed records exceed this, bytes.
pub const CHUNK_SIZE: usize = 4 * 1024 * 1024;

/// A channel's MCAP metadata: its period and the unit of each field.
fn channel_metadata(c: &Channel) -> BTreeMap<String, String> {
    let units: Vec<String> = c
        .fields
        .iter()
        .map(|f| format!("{}={}", f.name, f.unit))
        .collect();
    BTreeMap::from([
        ("period_ns".to_string(), c.period_ns.to_string()),
        ("units".to_string(), units.join(",")),
    ])
}

/// The MCAP bytes of `rec` (`path` only labels errors). Deterministic: the
/// same recording gives the same bytes.
pub fn to_mcap_bytes(rec: &Recording, path: &Path) -> Result<Vec<u8>, RecordingError> {
    to_mcap_bytes_as(rec, path, Encoding::Json)
}

/// [`to_mcap_bytes`] with the messages in `encoding`.
pub fn to_mcap_bytes_as(
    rec: &Recording,
    path: &Path,
    encoding: Encoding,
) -> Result<Vec<u8>, RecordingError> {
    encode(rec, path, ChunkCompression::Zstd(ZSTD_LEVEL), encoding)
}

fn encode(
    rec: &Recording,
    path: &Path,
    compression: ChunkCompression,
    encoding: Encoding,
) -> Result<Vec<u8>, RecordingError> {
    let mut e = StreamEncoder::with_compression(&rec.channels, path, compression, encoding)?;
    // the message index alone takes 16 bytes a message, the compressed
    // JSON about as much again
    let messages: usize = rec.channels.iter().map(Channel::len).sum();
    e.w.reserve(messages * 32);
    let rows: Vec<Rows> = rec
        .channels
        .iter()
        .map(|c| Rows {
            times_ns: &c.times_ns,
            values: &c.values,
        })
        .collect();
    e.rows(&rows)?;
    Ok(e.finish(&rec.metadata))
}

/// New rows of one channel for [`StreamEncoder::rows`]: times and the
/// row-major values, as in [`Channel`].
#[derive(Debug, Clone, Copy)]
pub struct Rows<'a> {
    pub times_ns: &'a [i64],
    pub values: &'a [f64],
}

/// [`to_mcap_bytes`] for a recording that arrives in pieces: the rows of
/// every channel in consecutive blocks, each block holding every row before
/// some time and nothing at or after it that a later block holds (as a
/// simulation produces them). The bytes are those `to_mcap_bytes` gives for
/// the whole recording, so the encoding can run on another thread while
/// the recording is still being made.
pub struct StreamEncoder {
    w: McapWriter,
    path: PathBuf,
    topics: Vec<String>,
    fields: Vec<Vec<Field>>,
    encoders: Vec<MessageEncoder>,
    ids: Vec<u16>,
    /// Messages written per channel (their sequence numbers).
    written: Vec<usize>,
}

impl StreamEncoder {
    /// An encoder for recordings with the channels of `channels` (only their
    /// topics and fields are used; `path` labels errors).
    pub fn new(channels: &[Channel], path: &Path) -> Result<StreamEncoder, RecordingError> {
        Self::new_as(channels, path, (Encoding::Json, Compression::Zstd))
    }

    /// [`StreamEncoder::new`] with the messages in `encoding`, the chunks
    /// stored with `compression`.
    pub fn new_as(
        channels: &[Channel],
        path: &Path,
        (encoding, compression): (Encoding, Compression),
    ) -> Result<StreamEncoder, RecordingError> {
        Self::with_compression(channels, path, compression.chunks(), encoding)
    }

    fn with_compression(
        channels: &[Channel],
        path: &Path,
        compression: ChunkCompression,
        encoding: Encoding,
    ) -> Result<StreamEncoder, RecordingError> {
        let library = format!("drivebench {}", env!("CARGO_PKG_VERSION"));
        let mut w = McapWriter::new(&library, compression, CHUNK_SIZE);
        let mut ids = Vec::new();
        for c in channels {
            let spec = schema::spec(&c.topic).ok_or_else(|| {
                RecordingError::at(path, &c.topic, None, "not a drivebench channel")
            })?;
            let (schema_encoding, name, data) = encoding.schema(spec);
            let sid = w.add_schema(&name, schema_encoding, data.as_bytes());
            let meta = channel_metadata(c);
            ids.push(w.add_channel(sid, &c.topic, encoding.message_encoding(), &meta));
        }
        Ok(StreamEncoder {
            w,
            path: path.to_path_buf(),
            topics: channels.iter().map(|c| c.topic.clone()).collect(),
            fields: channels.iter().map(|c| c.fields.clone()).collect(),
            encoders: channels
                .iter()
                .map(|c| MessageEncoder::new(encoding, &c.fields))
                .collect(),
            ids,
            written: vec![0; channels.len()],
        })
    }

    /// The next block: new rows of every channel, in channel order.
    pub fn rows(&mut self, rows: &[Rows]) -> Result<(), RecordingError> {
        assert_eq!(rows.len(), self.ids.len(), "rows for every channel");
        // messages in time order across channels (channel order breaks ties)
        let mut cursors = vec![0usize; rows.len()];
        loop {
            let mut best: Option<(i64, usize)> = None;
            for (k, r) in rows.iter().enumerate() {
                if let Some(&t) = r.times_ns.get(cursors[k]) {
                    if best.is_none_or(|(bt, _)| t < bt) {
                        best = Some((t, k));
                    }
                }
            }
            let Some((t, k)) = best else { break };
            if t < 0 {
                return Err(RecordingError::at(
                    &self.path,
                    &self.topics[k],
                    Some(t),
                    "negative time",
                ));
            }
            let fields = &self.fields[k];
            let n = fields.len();
            let i = cursors[k];
            let row = &rows[k].values[i * n..(i + 1) * n];
            let enc = &self.encoders[k];
            let seq = self.written[k] as u32;
            self.w
                .message(self.ids[k], seq, t as u64, |b| enc.message(fields, row, b))
                .map_err(|m| RecordingError::at(&self.path, &self.topics[k], Some(t), m))?;
            cursors[k] += 1;
            self.written[k] += 1;
        }
        Ok(())
    }

    /// The bytes finished so far, taken out (to write a file as it is
    /// made); [`StreamEncoder::finish`] then gives the rest.
    pub fn take_written(&mut self) -> Vec<u8> {
        self.w.take_written()
    }

    /// Adds the metadata records and returns the MCAP bytes (those not
    /// taken).
    pub fn finish(mut self, metadata: &BTreeMap<String, BTreeMap<String, String>>) -> Vec<u8> {
        for (name, kv) in metadata {
            self.w.metadata(name, kv);
        }
        self.w.finish()
    }
}

/// Reads and validates an MCAP recording.
pub fn read_mcap(path: &Path) -> Result<Recording, RecordingError> {
    let bytes =
        std::fs::read(path).map_err(|e| RecordingError::new(path, format!("cannot read: {e}")))?;
    from_mcap_bytes(&bytes, path)
}

/// The latest time a recording may hold: 2^62 ns, 146 years (a log in Unix
/// epoch nanoseconds is about 2^60.6 ns). The headroom to `i64::MAX` keeps
/// every frame-time sum of a replay clear of overflow.
pub const MAX_TIME_NS: i64 = 1 << 62;

/// Parses and validates MCAP bytes (`path` labels errors).
///
/// The container is checked by [`mcap_reader`] (every CRC, every length and
/// offset, the summary against the data); then: every channel is a known
/// drivebench topic with its JSON schema; the required channels are
/// present; each message decodes into its channel's fields
/// ([`message::decode_row`]: no duplicate or unknown keys, finite numbers,
/// counts as integers in range); per channel, times strictly increase, the
/// spacing matches the declared rate with no gaps; and every channel spans
/// the same time as the others.
pub fn from_mcap_bytes(bytes: &[u8], path: &Path) -> Result<Recording, RecordingError> {
    let mut channels: Vec<Channel> = Vec::new();
    let metadata = read_rows(bytes, &|_, _| {}, path, |declared| {
        channels = declared.to_vec();
        |k: usize, t: i64, row: &[f64]| {
            let c = &mut channels[k];
            c.times_ns.push(t);
            c.values.extend_from_slice(row);
        }
    })?;
    Ok(Recording { channels, metadata })
}

/// The topics a recording's summary declares (nothing else is read).
pub fn declared_topics(bytes: &[u8]) -> Result<Vec<String>, String> {
    let file = mcap_reader::McapFile::open(bytes)?;
    Ok(file
        .declarations()
        .channels
        .values()
        .map(|c| c.topic.clone())
        .collect())
}

/// Rows per batch from the reader thread to the consumer.
const BATCH_ROWS: usize = 4096;

/// Rows decoded on the reader thread: per channel a column of its rows'
/// times and values (each row its channel's field count), so a consumer
/// takes a channel's rows in one loop ([`RowBatch::channel`]), and, when
/// asked for, the channels in file order ([`RowBatch::in_file_order`]).
/// A column's values grow to the most rows it has held and stay: a
/// batch handed back is filled again in place, with no growing or zeroing
/// per message.
#[derive(Debug, Default)]
pub struct RowBatch {
    columns: Vec<Column>,
    /// The channel index of each row, in file order (kept only when the
    /// consumer reads the rows in file order).
    order: Vec<u32>,
    /// Rows held, of every channel.
    rows: usize,
}

/// One channel's rows in a [`RowBatch`]: `times[i]` and
/// `values[i * width..][..width]`, `values` holding at least that much.
#[derive(Debug, Default)]
struct Column {
    times: Vec<i64>,
    values: Vec<f64>,
    width: usize,
    /// The values used: `times.len() * width`.
    end: usize,
}

impl Column {
    fn new(width: usize) -> Column {
        Column {
            times: Vec::with_capacity(BATCH_ROWS),
            values: Vec::new(),
            width,
            end: 0,
        }
    }
}

/// One channel's rows of a batch, in time order: the times and the
/// values, `width` a row.
#[derive(Debug, Clone, Copy)]
pub struct ChannelRows<'a> {
    pub times: &'a [i64],
    pub values: &'a [f64],
    pub width: usize,
}

impl ChannelRows<'_> {
    /// Rows held.
    pub fn len(&self) -> usize {
        self.times.len()
    }

    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// Field `j` of row `i`.
    #[inline]
    pub fn value(&self, i: usize, j: usize) -> f64 {
        self.values[i * self.width + j]
    }
}

impl RowBatch {
    /// An empty batch for channels of `widths` values a row.
    fn new(widths: &[usize]) -> RowBatch {
        RowBatch {
            columns: widths.iter().map(|&width| Column::new(width)).collect(),
            order: Vec::new(),
            rows: 0,
        }
    }

    /// Emptied, to be filled again.
    fn clear(&mut self) {
        for c in &mut self.columns {
            c.times.clear();
            c.end = 0;
        }
        self.order.clear();
        self.rows = 0;
    }

    /// The declared channels (empty ones included).
    pub fn channels(&self) -> usize {
        self.columns.len()
    }

    /// Channel `k`'s rows (none for an index past the declared ones).
    pub fn channel(&self, k: usize) -> ChannelRows<'_> {
        match self.columns.get(k) {
            Some(c) => ChannelRows {
                times: &c.times,
                values: &c.values[..c.times.len() * c.width],
                width: c.width,
            },
            None => ChannelRows {
                times: &[],
                values: &[],
                width: 0,
            },
        }
    }

    /// Each row as `consume(channel, time, row)`, in file order (a batch
    /// read by [`read_batches_of`] with `ordered`).
    fn in_file_order(&self, consume: &mut impl FnMut(usize, i64, &[f64])) {
        let mut next = vec![0usize; self.columns.len()];
        for &k in &self.order {
            let k = k as usize;
            let c = &self.columns[k];
            let i = next[k];
            next[k] = i + 1;
            consume(k, c.times[i], &c.values[i * c.width..(i + 1) * c.width]);
        }
    }
}

/// What stops the reader thread's walk through the messages.
enum Halt {
    /// The consumer has gone (it panicked): there is nobody to decode for.
    Stopped,
    /// A message is refused: the error reading the recording gives.
    Bad(RecordingError),
}

/// What one channel's messages spanned: for the spacing and span checks.
#[derive(Debug, Clone, Copy, Default)]
struct Span {
    first: Option<i64>,
    last: i64,
}

/// The checks and the decoding of each message, on the reader thread: its
/// channel known, its time a drive time, its JSON decoded (the wanted
/// fields into values, the others only checked), its spacing one period.
struct Decoding<'a> {
    path: &'a Path,
    /// Per declared channel, what its messages need, in one place (one
    /// look-up and one bounds check a message, not one per table).
    per: Vec<ChannelDecoding<'a>>,
    /// channel id → index in `per`, by array (no map lookup per message);
    /// [`UNDECLARED`] for an id no channel has
    index_of: Vec<u32>,
    scratch: Vec<f64>,
    /// The rows' file order is kept ([`RowBatch::in_file_order`]): the
    /// channel index of each row since the last batch.
    ordered: bool,
    order: Vec<u32>,
    /// Rows decoded since the last batch, of every channel.
    rows: usize,
}

/// `values` grown to hold at least `to` (doubled, so a column grows a few
/// times per batch at most, and never again once the batch is reused).
#[cold]
#[inline(never)]
fn grow(values: &mut Vec<f64>, to: usize) {
    let len = to.max(values.len() * 2).max(64);
    values.resize(len, 0.0);
}

/// An id of [`Decoding::index_of`] that names no declared channel.
const UNDECLARED: u32 = u32::MAX;

/// What [`Decoding`] keeps of one channel.
struct ChannelDecoding<'a> {
    decoder: MessageDecoder<'a>,
    topic: &'a str,
    width: usize,
    /// The steps its messages' times may take ([`Steps`]).
    steps: Steps,
    /// Some field of the channel is wanted. A channel none of whose fields
    /// is wanted is checked as strictly (decoded into `scratch`) but hands
    /// on no rows: its rows would hold only zeros, and the consumer passes
    /// over them.
    emits: bool,
    span: Span,
    /// The rows decoded since the last batch ([`Decoding::batch`]).
    column: Column,
}

impl Decoding<'_> {
    /// Decodes `msg` onto the end of its channel's column, or gives its
    /// error (the rows then as they were).
    #[inline(always)]
    fn message(&mut self, msg: mcap_reader::Message) -> Result<(), RecordingError> {
        let path = self.path;
        let k = self
            .index_of
            .get(usize::from(msg.channel_id))
            .map_or(UNDECLARED, |&k| k) as usize;
        let Some(c) = self.per.get_mut(k) else {
            return Err(undeclared(path, msg.channel_id));
        };
        if msg.log_time > MAX_TIME_NS as u64 {
            return Err(beyond_drive_time(path, c.topic, msg.log_time));
        }
        let t = msg.log_time as i64;
        let row = if c.emits {
            let col = &mut c.column;
            let (from, to) = (col.end, col.end + c.width);
            if col.values.len() < to {
                grow(&mut col.values, to);
            }
            &mut col.values[from..to]
        } else {
            let Some(row) = self.scratch.get_mut(..c.width) else {
                unreachable!("scratch holds the widest row");
            };
            row
        };
        // (each check returns at once: a result merged from the two paths
        // is moved through memory, a stall per message; a refused row is
        // not counted in the batch)
        let fast = match &c.decoder {
            MessageDecoder::Cdr { layout, plan, .. } => layout.decode_fast(plan, msg.data, row),
            MessageDecoder::Json(_) => false,
        };
        if !fast {
            if let Err(m) = c.decoder.decode_into(msg.data, row) {
                return Err(RecordingError::at(path, c.topic, Some(t), m));
            }
        }
        let span = &mut c.span;
        if span.first.is_some() {
            if let Err(m) = c.steps.check(span.last, t) {
                return Err(RecordingError::at(path, c.topic, Some(t), m));
            }
        } else {
            span.first = Some(t);
        }
        span.last = t;
        if c.emits {
            c.column.end += c.width;
            c.column.times.push(t);
            self.rows += 1;
            if self.ordered {
                self.order.push(k as u32);
            }
        }
        Ok(())
    }

    /// The rows decoded since the last batch, as a batch, `next`'s
    /// (emptied) columns taking their place.
    fn batch(&mut self, mut next: RowBatch) -> RowBatch {
        next.clear();
        for (c, col) in self.per.iter_mut().zip(&mut next.columns) {
            std::mem::swap(&mut c.column, col);
        }
        std::mem::swap(&mut self.order, &mut next.order);
        next.rows = std::mem::take(&mut self.rows);
        next
    }

    /// Each channel's span, in channel order.
    fn spans(&self) -> Vec<Span> {
        self.per.iter().map(|c| c.span).collect()
    }
}

#[cold]
#[inline(never)]
fn undeclared(path: &Path, channel_id: u16) -> RecordingError {
    RecordingError::new(
        path,
        format!("message on channel id {channel_id} not in the summary"),
    )
}

#[cold]
#[inline(never)]
fn beyond_drive_time(path: &Path, topic: &str, log_time: u64) -> RecordingError {
    RecordingError::at(
        path,
        topic,
        None,
        format!("log time {log_time} ns is beyond 2^62 ns (146 years): not a drive time"),
    )
}

/// The reader thread's end of [`read_decoded`]: each message decoded, and
/// the rows sent on a batch at a time, the batches the consumer is done
/// with filled again.
struct Feed<'a, 'w> {
    decoding: Decoding<'a>,
    tx: std::sync::mpsc::SyncSender<RowBatch>,
    spent: std::sync::mpsc::Receiver<RowBatch>,
    widths: &'w [usize],
}

impl Feed<'_, '_> {
    #[inline(always)]
    fn message(&mut self, m: mcap_reader::Message) -> Result<(), Halt> {
        self.decoding.message(m).map_err(Halt::Bad)?;
        if self.decoding.rows == BATCH_ROWS {
            return self.send();
        }
        Ok(())
    }

    /// The rows decoded so far sent on as a batch.
    #[inline(never)]
    fn send(&mut self) -> Result<(), Halt> {
        let next = self
            .spent
            .try_recv()
            .unwrap_or_else(|_| RowBatch::new(self.widths));
        let batch = self.decoding.batch(next);
        self.tx.send(batch).map_err(|_| Halt::Stopped)
    }
}

/// [`mcap_reader::McapFile::read_messages`] with the container (CRCs,
/// decompression, the record checks) and the messages' decoding
/// ([`Decoding`]) on their own thread, straight from the decompressed
/// chunk, and the decoded rows handed to `consume` on this one, in
/// batches ([`RowBatch`]), in file order. The first error in file order
/// wins, as reading on one thread: every row before it is consumed first.
/// Returns the metadata records and each channel's span.
fn read_decoded<F: FnMut(&RowBatch)>(
    file: &mcap_reader::McapFile,
    decoding: Decoding,
    consume: &mut F,
) -> Result<(mcap_reader::MetadataRecords, Vec<Span>), RecordingError> {
    let path = decoding.path;
    let widths: Vec<usize> = decoding.per.iter().map(|c| c.width).collect();
    std::thread::scope(|s| {
        let (tx, rx) = std::sync::mpsc::sync_channel::<RowBatch>(4);
        // spent batches go back to the reader, to be filled again without
        // growing new buffers (page faults, copies)
        let (back, spent) = std::sync::mpsc::channel::<RowBatch>();
        let widths = &widths;
        let reader = s.spawn(move || {
            let mut feed = Feed {
                decoding,
                tx,
                spent,
                widths,
            };
            // (inlined into the chunk's walk, and with it the decoding:
            // one loop per chunk rather than a call, a frame saved and
            // restored and a result through memory per message)
            let r = file.read_messages(
                #[inline(always)]
                |m| feed.message(m),
            );
            let Feed {
                mut decoding, tx, ..
            } = feed;
            if decoding.rows > 0 {
                let _ = tx.send(decoding.batch(RowBatch::new(widths)));
            }
            r.map(|metadata| (metadata, decoding.spans()))
        });
        for batch in rx {
            consume(&batch);
            let _ = back.send(batch);
        }
        let read = reader.join().expect("the container reader does not panic");
        read.map_err(|e| match e {
            mcap_reader::ReadError::Container(m) => RecordingError::new(path, m),
            mcap_reader::ReadError::Caller(Halt::Bad(e)) => e,
            mcap_reader::ReadError::Caller(Halt::Stopped) => {
                unreachable!("the consumer takes every batch")
            }
        })
    })
}

/// Parses and validates MCAP bytes as [`from_mcap_bytes`] does, handing
/// each message's row to a consumer as it is decoded instead of keeping
/// it, and telling `release` of the bytes it has passed
/// ([`mcap_reader::Release`]): `start` sees the declared channels (empty, in channel-id order) and
/// gives the consumer, which is called with the channel's index, the time
/// and the row, in file order. Returns the metadata records. The errors are
/// those of [`from_mcap_bytes`], found in the same order; an error may come
/// after rows were consumed.
pub fn read_rows<F: FnMut(usize, i64, &[f64])>(
    bytes: &[u8],
    release: &mcap_reader::Release<'_>,
    path: &Path,
    start: impl FnOnce(&[Channel]) -> F,
) -> Result<BTreeMap<String, BTreeMap<String, String>>, RecordingError> {
    read_rows_of(bytes, release, path, &|_, _| true, start)
}

/// [`read_rows`] with only the fields `wanted(topic, field)` asks for
/// decoded into the rows; the others hold 0, and a channel none of whose
/// fields is asked for gives no rows at all. A field not asked for is
/// still checked as strictly ([`message::RowDecoder::wanting`]): the
/// errors are the same, and so are the wanted fields' values.
pub fn read_rows_of<F: FnMut(usize, i64, &[f64])>(
    bytes: &[u8],
    release: &mcap_reader::Release<'_>,
    path: &Path,
    wanted: &dyn Fn(&str, &str) -> bool,
    start: impl FnOnce(&[Channel]) -> F,
) -> Result<BTreeMap<String, BTreeMap<String, String>>, RecordingError> {
    read_batches(bytes, release, path, wanted, true, |channels| {
        let mut consume = start(channels);
        move |batch: &RowBatch| batch.in_file_order(&mut consume)
    })
}

/// [`read_rows_of`] with the rows handed over a batch at a time, each
/// channel's as a column ([`RowBatch::channel`]): a channel's rows in
/// time order, the batches in file order (rows of different channels in
/// one batch have no order between them). The errors are
/// [`read_rows_of`]'s.
pub fn read_batches_of<F: FnMut(&RowBatch)>(
    bytes: &[u8],
    release: &mcap_reader::Release<'_>,
    path: &Path,
    wanted: &dyn Fn(&str, &str) -> bool,
    start: impl FnOnce(&[Channel]) -> F,
) -> Result<BTreeMap<String, BTreeMap<String, String>>, RecordingError> {
    read_batches(bytes, release, path, wanted, false, start)
}

/// [`read_batches_of`], the batches' file order kept when `ordered`.
fn read_batches<F: FnMut(&RowBatch)>(
    bytes: &[u8],
    release: &mcap_reader::Release<'_>,
    path: &Path,
    wanted: &dyn Fn(&str, &str) -> bool,
    ordered: bool,
    start: impl FnOnce(&[Channel]) -> F,
) -> Result<BTreeMap<String, BTreeMap<String, String>>, RecordingError> {
    let container = |e: String| RecordingError::new(path, e);
    let file = mcap_reader::McapFile::open(bytes)
        .map_err(container)?
        .releasing(release);
    let (channels, encodings, by_id) = known_channels(file.declarations(), path)?;
    let per = channels
        .iter()
        .zip(&encodings)
        .map(|(c, &e)| {
            let asked: Vec<bool> = c.fields.iter().map(|f| wanted(&c.topic, &f.name)).collect();
            let emits = asked.is_empty() || asked.iter().any(|&a| a);
            let decoder = match e {
                Encoding::Json => {
                    MessageDecoder::Json(message::RowDecoder::wanting(&c.fields, asked))
                }
                Encoding::Cdr => {
                    let layout = cdr::Layout::new(&c.fields);
                    MessageDecoder::Cdr {
                        plan: layout.plan(&asked),
                        layout,
                        fields: &c.fields,
                        wanted: asked,
                    }
                }
            };
            ChannelDecoding {
                decoder,
                topic: &c.topic,
                width: c.fields.len(),
                steps: Steps::of(c.period_ns),
                emits,
                span: Span::default(),
                column: Column::new(c.fields.len()),
            }
        })
        .collect();
    let mut index_of = vec![UNDECLARED; by_id.keys().last().map_or(0, |&id| usize::from(id) + 1)];
    for (&id, &k) in &by_id {
        index_of[usize::from(id)] = u32::try_from(k).expect("at most 65536 channels");
    }
    let decoding = Decoding {
        path,
        per,
        index_of,
        scratch: vec![0.0; channels.iter().map(|c| c.fields.len()).max().unwrap_or(0)],
        ordered,
        order: Vec::new(),
        rows: 0,
    };
    let mut consume = start(&channels);
    let (metadata_records, spans) = read_decoded(&file, decoding, &mut consume)?;
    same_span(&channels, &spans, path)?;
    let mut metadata = BTreeMap::new();
    for (name, map) in metadata_records {
        if metadata.insert(name.clone(), map).is_some() {
            return Err(RecordingError::new(
                path,
                format!("metadata record `{name}` appears twice"),
            ));
        }
    }
    Ok(metadata)
}

/// The declared channels, each checked against the drivebench topic it
/// names and one of the two encodings; returns them in channel-id order,
/// each one's encoding, and the id → index map.
#[allow(clippy::type_complexity)]
fn known_channels(
    decl: &mcap_reader::Declarations,
    path: &Path,
) -> Result<(Vec<Channel>, Vec<Encoding>, BTreeMap<u16, usize>), RecordingError> {
    let mut channels: Vec<Channel> = Vec::new();
    let mut encodings: Vec<Encoding> = Vec::new();
    let mut by_id: BTreeMap<u16, usize> = BTreeMap::new();
    for (&id, ch) in &decl.channels {
        let topic = ch.topic.as_str();
        let spec = schema::spec(topic).ok_or_else(|| {
            RecordingError::at(
                path,
                topic,
                None,
                "unknown channel (not a drivebench topic)",
            )
        })?;
        let sch = decl
            .schemas
            .get(&ch.schema_id)
            .ok_or_else(|| RecordingError::at(path, topic, None, "channel has no schema"))?;
        let encoding = [Encoding::Json, Encoding::Cdr]
            .into_iter()
            .find(|e| {
                let (schema_encoding, name, _) = e.schema(spec);
                sch.name == name
                    && sch.encoding == schema_encoding
                    && ch.message_encoding == e.message_encoding()
            })
            .ok_or_else(|| {
                RecordingError::at(
                    path,
                    topic,
                    None,
                    format!(
                        "unknown schema `{}` ({}, messages {}); expected `{}` (jsonschema, json) or `{}` (ros2msg, cdr)",
                        sch.name,
                        sch.encoding,
                        ch.message_encoding,
                        spec.schema_name,
                        cdr::schema_name(spec)
                    ),
                )
            })?;
        if sch.data != encoding.schema(spec).2.as_bytes() {
            return Err(RecordingError::at(
                path,
                topic,
                None,
                format!("schema `{}` differs from this drivebench's", sch.name),
            ));
        }
        let declared: i64 = ch
            .metadata
            .get("period_ns")
            .and_then(|p| p.parse().ok())
            .ok_or_else(|| {
                RecordingError::at(path, topic, None, "channel metadata lacks period_ns")
            })?;
        if declared != spec.period_ns {
            return Err(RecordingError::at(
                path,
                topic,
                None,
                format!(
                    "rate mismatch: declared period {declared} ns, the format says {} ns",
                    spec.period_ns
                ),
            ));
        }
        if channels.iter().any(|c| c.topic == topic) {
            return Err(RecordingError::at(
                path,
                topic,
                None,
                "channel appears twice",
            ));
        }
        by_id.insert(id, channels.len());
        channels.push(Channel::from_spec(spec));
        encodings.push(encoding);
    }
    for spec in CHANNELS.iter().filter(|s| s.required) {
        if !channels.iter().any(|c| c.topic == spec.topic) {
            return Err(RecordingError::at(
                path,
                spec.topic,
                None,
                "missing channel",
            ));
        }
    }
    Ok((channels, encodings, by_id))
}

/// The step from one sample to the next must be one period: no duplicate,
/// nothing backwards, no gap over 1.5 periods, no spacing below 0.9 (the
/// arithmetic is in `i128`, so no timestamp can make it wrap).
#[cfg(test)]
fn spacing(last: i64, t: i64, period_ns: i64) -> Result<(), String> {
    Steps::of(period_ns).check(last, t)
}

/// The steps of a channel's times that [`spacing_slow`] passes, as the
/// range of `i64` steps decided at once: `dt * 2 <= 3 * p` is
/// `dt <= ⌊3p/2⌋` and `dt * 10 >= 9 * p` is `dt >= ⌈9p/10⌉`, and the step
/// is positive (computed in `i128`: every period has its exact range, empty
/// for a period of 0 or less); a step outside it, or one that does not fit
/// `i64`, goes to [`spacing_slow`], which says why.
#[derive(Debug, Clone, Copy)]
struct Steps {
    least: i64,
    most: i64,
    period_ns: i64,
}

impl Steps {
    fn of(period_ns: i64) -> Steps {
        let p = i128::from(period_ns);
        let least = (9 * p).div_euclid(10) + i128::from((9 * p).rem_euclid(10) != 0);
        let most = (3 * p).div_euclid(2);
        let fit =
            |x: i128| i64::try_from(x.clamp(i64::MIN.into(), i64::MAX.into())).expect("clamped");
        Steps {
            least: fit(least.max(1)),
            most: fit(most),
            period_ns,
        }
    }

    /// [`spacing_slow`]'s answer for the step from `last` to `t`.
    #[inline]
    fn check(self, last: i64, t: i64) -> Result<(), String> {
        if let Some(dt) = t.checked_sub(last) {
            if dt >= self.least && dt <= self.most {
                return Ok(());
            }
        }
        spacing_slow(last, t, self.period_ns)
    }
}

/// [`spacing`] in `i128`, with the error.
#[cold]
fn spacing_slow(last: i64, t: i64, period_ns: i64) -> Result<(), String> {
    if t == last {
        return Err("duplicate timestamp".into());
    }
    if t < last {
        return Err(format!(
            "timestamp goes backwards (previous {:.6} s)",
            last as f64 * 1e-9
        ));
    }
    let dt = i128::from(t) - i128::from(last);
    let period = i128::from(period_ns);
    if dt * 2 > period * 3 {
        return Err(format!(
            "gap of {:.3} ms (period {:.3} ms)",
            dt as f64 * 1e-6,
            period_ns as f64 * 1e-6
        ));
    }
    if dt * 10 < period * 9 {
        return Err(format!(
            "rate mismatch: spacing {:.3} ms, declared period {:.3} ms",
            dt as f64 * 1e-6,
            period_ns as f64 * 1e-6
        ));
    }
    Ok(())
}

/// Every channel must cover the same span of time: each starts within one
/// period of the earliest start and ends within one period of the latest
/// end, the period being the slower of the two channels' (or the error says
/// which starts late or ends early). A declared channel without messages is
/// an error too.
fn same_span(channels: &[Channel], spans: &[Span], path: &Path) -> Result<(), RecordingError> {
    if let Some(k) = spans.iter().position(|s| s.first.is_none()) {
        return Err(RecordingError::at(
            path,
            &channels[k].topic,
            None,
            "channel is declared but has no messages",
        ));
    }
    let first = |k: usize| spans[k].first.expect("not empty");
    let last = |k: usize| spans[k].last;
    let all = 0..channels.len();
    let (Some(early), Some(late)) = (
        all.clone().min_by_key(|&k| first(k)),
        all.clone().max_by_key(|&k| last(k)),
    ) else {
        return Ok(());
    };
    let secs = |ns: i128| ns as f64 * 1e-9;
    let slack = |a: usize, b: usize| channels[a].period_ns.max(channels[b].period_ns);
    for (c, ch) in channels.iter().enumerate() {
        let starts = i128::from(first(c)) - i128::from(first(early));
        if starts > i128::from(slack(c, early)) {
            return Err(RecordingError::at(
                path,
                &ch.topic,
                Some(first(c)),
                format!(
                    "starts late: {:.3} s after {} (allowed: one period, {:.3} ms)",
                    secs(starts),
                    channels[early].topic,
                    slack(c, early) as f64 * 1e-6
                ),
            ));
        }
    }
    for (c, ch) in channels.iter().enumerate() {
        let ends = i128::from(last(late)) - i128::from(last(c));
        if ends > i128::from(slack(c, late)) {
            return Err(RecordingError::at(
                path,
                &ch.topic,
                Some(last(c)),
                format!(
                    "ends early: {:.3} s before {} (allowed: one period, {:.3} ms)",
                    secs(ends),
                    channels[late].topic,
                    slack(c, late) as f64 * 1e-6
                ),
            ));
        }
    }
    Ok(())
}

/// The identity of a recording file: XXH3-64 of its bytes, hex. A golden
/// trace records it (`recording_hash`; FNV-1a 64 in goldens of trace
/// schema 2–4), so `check` can tell a changed recording from drift.
pub fn content_hash(bytes: &[u8]) -> String {
    format!("{:016x}", crate::util::fnv::xxh3(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The formatting `push_fixed` replaces.
    fn reference(decimals: u8, v: f64) -> String {
        let kind = FieldKind::Number { decimals };
        let q = kind.quantise(v);
        let q = if q == 0.0 { 0.0 } else { q };
        format!("{:.*}", decimals as usize, q)
    }

    fn fixed(decimals: u8, v: f64) -> String {
        let mut b = Vec::new();
        push_fixed(&mut b, FieldKind::Number { decimals }, decimals, v);
        String::from_utf8(b).expect("ASCII")
    }

    #[test]
    fn fixed_decimals_edge_cases() {
        for d in 0..=9u8 {
            for v in [
                0.0,
                -0.0,
                1e-12,
                -1e-12,
                0.5,
                -0.5,
                0.05,
                -0.005,
                1.0,
                -1.0,
                9.9995,
                -9.9995,
                123.456789,
                -0.0004999,
                0.0005,
                1e9,
                -1e9,
                3.0e14,
                12345.678901234,
            ] {
                assert_eq!(fixed(d, v), reference(d, v), "{v} with {d} decimals");
            }
        }
        // beyond the exact-integer path: the formatter itself
        assert_eq!(fixed(3, 1e14), reference(3, 1e14));
        assert_eq!(fixed(2, -7.5e17), reference(2, -7.5e17));
    }

    /// What `to_mcap_bytes` wrote with the `mcap` crate's writer, here
    /// with compression off.
    fn reference_mcap(rec: &Recording) -> Vec<u8> {
        let opts = mcap::WriteOptions::new()
            .compression(None)
            .chunk_size(Some(CHUNK_SIZE as u64))
            .profile("")
            .library(format!("drivebench {}", env!("CARGO_PKG_VERSION")));
        let mut w = opts.create(std::io::Cursor::new(Vec::new())).unwrap();
        let mut ids = Vec::new();
        for c in &rec.channels {
            let spec = schema::spec(&c.topic).unwrap();
            let sid = w
                .add_schema(
                    spec.schema_name,
                    SCHEMA_ENCODING,
                    spec.json_schema().as_bytes(),
                )
                .unwrap();
            let meta = channel_metadata(c);
            ids.push(
                w.add_channel(sid, &c.topic, MESSAGE_ENCODING, &meta)
                    .unwrap(),
            );
        }
        let mut cursors = vec![0usize; rec.channels.len()];
        loop {
            let mut best: Option<(i64, usize)> = None;
            for (k, c) in rec.channels.iter().enumerate() {
                if let Some(&t) = c.times_ns.get(cursors[k]) {
                    if best.is_none_or(|(bt, _)| t < bt) {
                        best = Some((t, k));
                    }
                }
            }
            let Some((t, k)) = best else { break };
            let c = &rec.channels[k];
            let mut text = String::from("{");
            for (j, (f, &v)) in c.fields.iter().zip(c.row(cursors[k])).enumerate() {
                if j > 0 {
                    text.push(',');
                }
                text.push_str(&format!("\"{}\":", f.name));
                match f.kind {
                    FieldKind::Number { decimals } => {
                        text.push_str(&reference(decimals, v));
                    }
                    FieldKind::Integer { .. } => text.push_str(&format!("{}", v.round() as i64)),
                    FieldKind::Bool => text.push_str(if v != 0.0 { "true" } else { "false" }),
                }
            }
            text.push('}');
            let header = mcap::records::MessageHeader {
                channel_id: ids[k],
                sequence: cursors[k] as u32,
                log_time: t as u64,
                publish_time: t as u64,
            };
            w.write_to_known_channel(&header, text.as_bytes()).unwrap();
            cursors[k] += 1;
        }
        for (name, kv) in &rec.metadata {
            w.write_metadata(&mcap::records::Metadata {
                name: name.clone(),
                metadata: kv.clone(),
            })
            .unwrap();
        }
        w.finish().unwrap();
        w.into_inner().into_inner()
    }

    /// A short synthetic recording spanning several chunks (small ones).
    fn sample_recording(seconds: i64) -> Recording {
        let mut channels = Vec::new();
        for spec in CHANNELS {
            let mut c = Channel::from_spec(spec);
            let n = seconds * 1_000_000_000 / spec.period_ns;
            for i in 0..n {
                let row: Vec<f64> = c
                    .fields
                    .iter()
                    .enumerate()
                    .map(|(j, f)| {
                        let v = ((i * 7 + j as i64 * 13) % 1000) as f64 * 0.0137 - 3.0;
                        match f.kind {
                            FieldKind::Integer { min, max } => v.clamp(min as f64, max as f64),
                            _ => v,
                        }
                    })
                    .collect();
                c.push(i * spec.period_ns, &row);
            }
            channels.push(c);
        }
        let mut metadata = BTreeMap::new();
        let mut kv = BTreeMap::new();
        kv.insert("seed".to_string(), "7".to_string());
        kv.insert("scenario".to_string(), "sample".to_string());
        metadata.insert(META_RUN.to_string(), kv);
        Recording { channels, metadata }
    }

    #[test]
    fn writer_matches_the_mcap_crate_byte_for_byte_without_compression() {
        // 30 s: several 4 MiB chunks
        let rec = sample_recording(30);
        let ours = encode(&rec, Path::new("t"), ChunkCompression::None, Encoding::Json).unwrap();
        let theirs = reference_mcap(&rec);
        assert!(ours == theirs, "{} vs {} bytes", ours.len(), theirs.len());
        let summary = mcap::read::Summary::read(&ours).unwrap().unwrap();
        assert!(summary.chunk_indexes.len() > 2);
    }

    /// The data-section CRC is computed as the walk reads the records (an
    /// uncompressed chunk's by the chunk's own CRC, combined): a good file
    /// reads, and a byte flipped inside a chunk is the data section's CRC
    /// mismatch, the error a CRC pass of its own before the walk gave.
    #[test]
    fn the_data_crc_is_checked_as_the_records_are_read() {
        let rec = sample_recording(30);
        for compression in [ChunkCompression::None, ChunkCompression::Zstd(ZSTD_LEVEL)] {
            let mut b = encode(&rec, Path::new("t"), compression, Encoding::Json).unwrap();
            assert_eq!(from_mcap_bytes(&b, Path::new("t")).unwrap(), rec);
            let at = b.len() / 3;
            b[at] ^= 1;
            let e = from_mcap_bytes(&b, Path::new("t")).unwrap_err().to_string();
            assert!(e.contains("data section CRC mismatch"), "{e}");
        }
    }

    /// A recording written with `compression` (named `name` in its chunk
    /// indexes) holds the records of the uncompressed file, each chunk's
    /// decompressed by `inflate` (the codec's own decoder), and reads back
    /// as the recording.
    fn compressed_chunks_hold_the_same_records(
        compression: ChunkCompression,
        name: &str,
        inflate: fn(&[u8], usize) -> Vec<u8>,
    ) {
        let rec = sample_recording(12);
        let plain = encode(&rec, Path::new("t"), ChunkCompression::None, Encoding::Json).unwrap();
        let packed = encode(&rec, Path::new("t"), compression, Encoding::Json).unwrap();
        let a = mcap::read::Summary::read(&plain).unwrap().unwrap();
        let b = mcap::read::Summary::read(&packed).unwrap().unwrap();
        assert_eq!(a.chunk_indexes.len(), b.chunk_indexes.len());
        for (ca, cb) in a.chunk_indexes.iter().zip(&b.chunk_indexes) {
            assert_eq!(cb.compression, name);
            assert_eq!(ca.uncompressed_size, cb.uncompressed_size);
            let data = |f: &[u8], c: &mcap::records::ChunkIndex| {
                let at = c.compressed_data_offset().unwrap() as usize;
                f[at..at + c.compressed_size as usize].to_vec()
            };
            let db = inflate(&data(&packed, cb), cb.uncompressed_size as usize);
            assert!(data(&plain, ca) == db);
        }
        assert_eq!(a.stats, b.stats);
        assert_eq!(from_mcap_bytes(&packed, Path::new("t")).unwrap(), rec);
        let cdr = encode(&rec, Path::new("t"), compression, Encoding::Cdr).unwrap();
        assert_eq!(from_mcap_bytes(&cdr, Path::new("t")).unwrap(), rec);
    }

    #[test]
    fn zstd_chunks_hold_the_same_records() {
        compressed_chunks_hold_the_same_records(
            ChunkCompression::Zstd(ZSTD_LEVEL),
            "zstd",
            |d, n| zstd::bulk::decompress(d, n).unwrap(),
        );
        // the stock reader reads them all
        let packed = to_mcap_bytes(&sample_recording(12), Path::new("t")).unwrap();
        let b = mcap::read::Summary::read(&packed).unwrap().unwrap();
        assert_eq!(
            mcap::MessageStream::new(&packed).unwrap().count(),
            b.stats.unwrap().message_count as usize
        );
    }

    /// LZ4 chunks (what the mcap CLI and ros2 bag write), each one LZ4
    /// frame, checked with lz4_flex's own decoder (the mcap crate here is
    /// built without lz4: its lz4 feature builds the C library).
    #[test]
    fn lz4_chunks_hold_the_same_records() {
        compressed_chunks_hold_the_same_records(ChunkCompression::Lz4, "lz4", |d, _| {
            use std::io::Read;
            let mut out = Vec::new();
            lz4_flex::frame::FrameDecoder::new(d)
                .read_to_end(&mut out)
                .unwrap();
            out
        });
    }

    /// The data section's CRC (in DataEnd) made that of the bytes as they
    /// are: a chunk's own error then shows (a data CRC mismatch wins).
    fn fix_data_crc(b: &mut [u8]) {
        let footer = b.len() - 8 - 20;
        let summary_start = u64::from_le_bytes(b[footer..footer + 8].try_into().unwrap());
        let data_end = summary_start as usize - 13;
        let crc = crc32fast::hash(&b[..data_end]);
        b[data_end + 9..data_end + 13].copy_from_slice(&crc.to_le_bytes());
    }

    /// Bad lz4 chunks are errors naming the chunk, never a panic: data that
    /// is not an LZ4 frame, and a frame longer than the size its chunk
    /// declares (read no further than one byte past it).
    #[test]
    fn bad_lz4_chunks_are_errors_naming_the_chunk() {
        let rec = sample_recording(12);
        let good = encode(&rec, Path::new("t"), ChunkCompression::Lz4, Encoding::Json).unwrap();
        let s = mcap::read::Summary::read(&good).unwrap().unwrap();
        let c = &s.chunk_indexes[1];
        let chunk = c.chunk_start_offset;
        let data = c.compressed_data_offset().unwrap() as usize;
        let mut garbage = good.clone();
        for b in &mut garbage[data..data + 64] {
            *b = 0x5a;
        }
        fix_data_crc(&mut garbage);
        let e = from_mcap_bytes(&garbage, Path::new("t"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!(
                "Chunk at byte {chunk}: lz4 data does not decompress"
            )),
            "{e}"
        );
        // the chunk's uncompressed size field, one byte short
        let at = chunk as usize + 1 + 8 + 16;
        let mut short = good.clone();
        short[at..at + 8].copy_from_slice(&(c.uncompressed_size - 1).to_le_bytes());
        fix_data_crc(&mut short);
        let e = from_mcap_bytes(&short, Path::new("t"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!(
                "Chunk at byte {chunk}: decompresses to more than {} bytes",
                c.uncompressed_size - 1
            )),
            "{e}"
        );
    }

    /// The summary's CRC (in the Footer) made that of the summary as it is.
    fn fix_summary_crc(b: &mut [u8]) {
        let footer = b.len() - 8 - 29;
        let summary_start = u64::from_le_bytes(b[footer + 9..footer + 17].try_into().unwrap());
        let crc = crc32fast::hash(&b[summary_start as usize..footer + 9 + 16]);
        b[footer + 25..footer + 29].copy_from_slice(&crc.to_le_bytes());
    }

    /// The summary's chunk indexes are compared with each chunk as the
    /// walk meets it (read again from the file, not held): an index that
    /// does not describe its chunk, the 3rd of several or the last, is the
    /// error naming that index and that chunk, as when they were compared
    /// after the walk; and an error of the walk's own (here the data CRC)
    /// still comes first.
    /// The records of `b[from..to]`: (offset, opcode, body range).
    fn records_in(b: &[u8], from: usize, to: usize) -> Vec<(usize, u8, std::ops::Range<usize>)> {
        let mut at = from;
        let mut out = Vec::new();
        while at < to {
            let len = u64::from_le_bytes(b[at + 1..at + 9].try_into().unwrap()) as usize;
            out.push((at, b[at], at + 9..at + 9 + len));
            at += 9 + len;
        }
        out
    }

    #[test]
    fn a_message_on_a_channel_not_yet_defined_in_its_chunk_is_the_error() {
        let rec = sample_recording(30);
        let good = encode(&rec, Path::new("t"), ChunkCompression::None, Encoding::Json).unwrap();
        from_mcap_bytes(&good, Path::new("t")).unwrap();
        let footer = good.len() - 8 - 29;
        let summary_start =
            u64::from_le_bytes(good[footer + 9..footer + 17].try_into().unwrap()) as usize;
        let (chunk_at, _, body) = records_in(&good, 8, summary_start - 13)
            .into_iter()
            .find(|r| r.1 == mcap_reader::op::CHUNK)
            .unwrap();
        // start, end, size, crc, compression "", records' length, records
        let records = body.start + 8 + 8 + 8 + 4 + 4 + 8..body.end;
        let (_, _, message) = records_in(&good, records.start, records.end)
            .into_iter()
            .find(|r| r.1 == mcap_reader::op::MESSAGE)
            .unwrap();
        let mut bad = good.clone();
        bad[message.start..message.start + 2].copy_from_slice(&77u16.to_le_bytes());
        let crc = crc32fast::hash(&bad[records.clone()]);
        bad[body.start + 24..body.start + 28].copy_from_slice(&crc.to_le_bytes());
        fix_data_crc(&mut bad);
        let e = from_mcap_bytes(&bad, Path::new("t"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!(
                "Message at byte {chunk_at}: channel id 77 is not defined before it (corrupt)"
            )),
            "{e}"
        );
    }

    #[test]
    fn statistics_whose_per_channel_counts_differ_are_the_error() {
        let rec = sample_recording(30);
        for compression in [ChunkCompression::None, ChunkCompression::Zstd(ZSTD_LEVEL)] {
            let good = encode(&rec, Path::new("t"), compression, Encoding::Json).unwrap();
            let footer = good.len() - 8 - 29;
            let summary_start =
                u64::from_le_bytes(good[footer + 9..footer + 17].try_into().unwrap()) as usize;
            let (at, _, body) = records_in(&good, summary_start, footer)
                .into_iter()
                .find(|r| r.1 == mcap_reader::op::STATISTICS)
                .unwrap();
            // the counts, times, then the map's length and (id, count)
            // entries: one message moved from the first channel's count to
            // the second's, the total the same
            let first = body.start + 46 + 2;
            let second = first + 10;
            let count = |b: &[u8], at: usize| u64::from_le_bytes(b[at..at + 8].try_into().unwrap());
            let mut bad = good.clone();
            bad[first..first + 8].copy_from_slice(&(count(&good, first) + 1).to_le_bytes());
            bad[second..second + 8].copy_from_slice(&(count(&good, second) - 1).to_le_bytes());
            fix_summary_crc(&mut bad);
            let e = from_mcap_bytes(&bad, Path::new("t"))
                .unwrap_err()
                .to_string();
            assert!(
                e.contains(&format!("Statistics at byte {at}: the counts or times")),
                "{e}"
            );
        }
    }

    /// The batches' columns, joined, are each channel's rows as the whole
    /// recording has them (a drive of many batches, rows of the unwanted
    /// fields 0, a channel of none of them without rows), and the rows in
    /// file order are the same rows.
    #[test]
    fn batches_are_each_channels_rows() {
        let rec = sample_recording(30);
        let path = Path::new("batches.mcap");
        let bytes = to_mcap_bytes(&rec, path).unwrap();
        let whole = from_mcap_bytes(&bytes, path).unwrap();
        let skipped = &whole.channels[1].topic;
        let wanted =
            |topic: &str, field: &str| topic != skipped.as_str() && !field.starts_with("edges");
        let mut joined: Vec<Channel> = Vec::new();
        let mut batches = 0;
        read_batches_of(&bytes, &|_, _| {}, path, &wanted, |declared| {
            joined = declared.to_vec();
            let joined = &mut joined;
            let batches = &mut batches;
            move |b: &RowBatch| {
                *batches += 1;
                assert_eq!(b.channels(), joined.len());
                for (k, c) in joined.iter_mut().enumerate() {
                    let rows = b.channel(k);
                    assert_eq!(rows.width, c.fields.len());
                    assert_eq!(rows.values.len(), rows.len() * rows.width);
                    c.times_ns.extend_from_slice(rows.times);
                    c.values.extend_from_slice(rows.values);
                }
            }
        })
        .unwrap();
        assert!(batches > 2, "{batches} batches");
        for (got, all) in joined.iter().zip(&whole.channels) {
            if &all.topic == skipped {
                assert!(got.is_empty(), "{}", all.topic);
                continue;
            }
            assert_eq!(got.times_ns, all.times_ns, "{}", all.topic);
            for i in 0..all.len() {
                for (j, f) in all.fields.iter().enumerate() {
                    let want = if f.name.starts_with("edges") {
                        0.0
                    } else {
                        all.row(i)[j]
                    };
                    assert_eq!(
                        got.row(i)[j].to_bits(),
                        want.to_bits(),
                        "{} {}",
                        all.topic,
                        f.name
                    );
                }
            }
        }
        // in file order (the writer's: time order across channels): every
        // row, each channel's in time order
        let mut seen = 0usize;
        let mut last = vec![i64::MIN; whole.channels.len()];
        let mut newest = i64::MIN;
        let (seen_ref, last_ref, whole_ref) = (&mut seen, &mut last, &whole);
        let newest_ref = &mut newest;
        read_rows(&bytes, &|_, _| {}, path, move |_| {
            move |k: usize, t: i64, row: &[f64]| {
                let c = &whole_ref.channels[k];
                assert!(t > last_ref[k] && t >= *newest_ref);
                last_ref[k] = t;
                *newest_ref = t;
                let i = c.times_ns.binary_search(&t).unwrap();
                assert_eq!(row, c.row(i));
                *seen_ref += 1;
            }
        })
        .unwrap();
        assert_eq!(seen, whole.channels.iter().map(Channel::len).sum::<usize>());
    }

    #[test]
    fn a_chunk_index_that_does_not_describe_its_chunk_is_the_error_naming_both() {
        let rec = sample_recording(30);
        for compression in [ChunkCompression::None, ChunkCompression::Zstd(ZSTD_LEVEL)] {
            let good = encode(&rec, Path::new("t"), compression, Encoding::Json).unwrap();
            let s = mcap::read::Summary::read(&good).unwrap().unwrap();
            assert!(s.chunk_indexes.len() > 3);
            // the summary's chunk index records, in order: (offset, chunk offset)
            let footer = good.len() - 8 - 29;
            let summary_start =
                u64::from_le_bytes(good[footer + 9..footer + 17].try_into().unwrap()) as usize;
            let mut at = summary_start;
            let mut indexes = Vec::new();
            while at < footer {
                let len = u64::from_le_bytes(good[at + 1..at + 9].try_into().unwrap()) as usize;
                if good[at] == mcap_reader::op::CHUNK_INDEX {
                    let chunk = u64::from_le_bytes(good[at + 25..at + 33].try_into().unwrap());
                    indexes.push((at, chunk));
                }
                at += 9 + len;
            }
            assert_eq!(indexes.len(), s.chunk_indexes.len());
            for &(ix, chunk) in [indexes[2], *indexes.last().unwrap()].iter() {
                let mut bad = good.clone();
                // its message end time one nanosecond later
                let end = ix + 9 + 8;
                let t = u64::from_le_bytes(bad[end..end + 8].try_into().unwrap());
                bad[end..end + 8].copy_from_slice(&(t + 1).to_le_bytes());
                fix_summary_crc(&mut bad);
                let e = from_mcap_bytes(&bad, Path::new("t"))
                    .unwrap_err()
                    .to_string();
                assert!(
                    e.contains(&format!(
                        "ChunkIndex at byte {ix}: does not describe the chunk at byte {chunk}"
                    )),
                    "{e}"
                );
                // with a byte of the data section flipped too, the data
                // CRC mismatch is the error
                bad[good.len() / 3] ^= 1;
                let e = from_mcap_bytes(&bad, Path::new("t"))
                    .unwrap_err()
                    .to_string();
                assert!(e.contains("data section CRC mismatch"), "{e}");
            }
        }
    }

    proptest! {
        /// The `i64` shortcut decides as the `i128` arithmetic does.
        #[test]
        fn spacing_shortcut_agrees(last in proptest::num::i64::ANY, step in -3_000_000i64..30_000_000, p in prop_oneof![Just(1_000_000i64), Just(5_000_000), Just(10_000_000), 1i64..i64::MAX, i64::MIN..=0], far in proptest::num::i64::ANY) {
            for t in [last.saturating_add(step), far] {
                prop_assert_eq!(spacing(last, t, p), spacing_slow(last, t, p));
            }
        }

        #[test]
        fn fixed_decimals_match_format(d in 0u8..=7, m in -1.0e6f64..1.0e6, e in -8i32..4) {
            let v = m * 10f64.powi(e);
            prop_assert_eq!(fixed(d, v), reference(d, v));
        }

        #[test]
        fn fixed_decimals_match_format_on_the_grid(d in 0u8..=7, n in -10_000_000i64..10_000_000, off in -0.5f64..0.5) {
            // values within a fraction of the last decimal of a grid point,
            // halfway cases included
            let s = 10f64.powi(d as i32);
            let v = (n as f64 + off) / s;
            prop_assert_eq!(fixed(d, v), reference(d, v));
        }
    }
}
