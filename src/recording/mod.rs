//! Recordings: the in-memory [`Recording`] (channels as time series, times
//! in integer nanoseconds) and its MCAP form ([`write_mcap`],
//! [`read_mcap`]): JSON messages with a JSON Schema per channel,
//! zstd-compressed chunks, summary with chunk and message indexes, metadata
//! records carrying scenario, vehicle, seed and drivebench version. See
//! `docs/recording-format.md`.
//!
//! The reader validates everything it reads and names file, channel and
//! time in its errors; replay reads recordings through it.

pub mod schema;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

pub use schema::{ChannelSpec, CHANNELS};

/// How a field is encoded in JSON.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldKind {
    /// A number written with a fixed number of decimals (its resolution).
    Number { decimals: u8 },
    /// An integer.
    Integer,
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
                (v * s).round() / s
            }
            FieldKind::Integer => v.round(),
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
    #[inline]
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

fn json_message(c: &Channel, i: usize, buf: &mut String) -> Result<(), String> {
    buf.clear();
    buf.push('{');
    for (k, (f, &v)) in c.fields.iter().zip(c.row(i)).enumerate() {
        if !v.is_finite() {
            return Err(format!("field {} is {v}", f.name));
        }
        if k > 0 {
            buf.push(',');
        }
        buf.push('"');
        buf.push_str(&f.name);
        buf.push_str("\":");
        match f.kind {
            FieldKind::Number { decimals } => {
                // quantised first, so the decimal text is exact; no "-0.00"
                let q = f.kind.quantise(v);
                let q = if q == 0.0 { 0.0 } else { q };
                let _ = write!(buf, "{:.*}", decimals as usize, q);
            }
            FieldKind::Integer => {
                let _ = write!(buf, "{}", v.round() as i64);
            }
            FieldKind::Bool => buf.push_str(if v != 0.0 { "true" } else { "false" }),
        }
    }
    buf.push('}');
    Ok(())
}

/// Writes `rec` to `path` as MCAP: to a temporary file beside it, renamed
/// into place only when complete, so an error never leaves a partial file.
pub fn write_mcap(rec: &Recording, path: &Path) -> Result<(), RecordingError> {
    let bytes = to_mcap_bytes(rec, path)?;
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let io = |e: std::io::Error| RecordingError::new(path, format!("cannot write: {e}"));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(&bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(io(e));
    }
    Ok(())
}

/// The MCAP bytes of `rec` (`path` only labels errors). Deterministic: the
/// same recording gives the same bytes.
pub fn to_mcap_bytes(rec: &Recording, path: &Path) -> Result<Vec<u8>, RecordingError> {
    let mcap_err = |e: mcap::McapError| RecordingError::new(path, format!("MCAP: {e}"));
    let opts = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .compression_level(9)
        .chunk_size(Some(4 * 1024 * 1024))
        .profile("")
        .library(format!("drivebench {}", env!("CARGO_PKG_VERSION")));
    let mut w = opts
        .create(std::io::Cursor::new(Vec::new()))
        .map_err(mcap_err)?;
    let mut ids = Vec::new();
    for c in &rec.channels {
        let spec = schema::spec(&c.topic)
            .ok_or_else(|| RecordingError::at(path, &c.topic, None, "not a drivebench channel"))?;
        let sid = w
            .add_schema(
                spec.schema_name,
                SCHEMA_ENCODING,
                spec.json_schema().as_bytes(),
            )
            .map_err(mcap_err)?;
        let mut meta = BTreeMap::new();
        meta.insert("period_ns".to_string(), c.period_ns.to_string());
        let units: Vec<String> = c
            .fields
            .iter()
            .map(|f| format!("{}={}", f.name, f.unit))
            .collect();
        meta.insert("units".to_string(), units.join(","));
        ids.push(
            w.add_channel(sid, &c.topic, MESSAGE_ENCODING, &meta)
                .map_err(mcap_err)?,
        );
    }
    // messages in time order across channels (channel order breaks ties)
    let mut cursors = vec![0usize; rec.channels.len()];
    let mut seq = vec![0u32; rec.channels.len()];
    let mut buf = String::with_capacity(512);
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
        if t < 0 {
            return Err(RecordingError::at(path, &c.topic, Some(t), "negative time"));
        }
        json_message(c, cursors[k], &mut buf)
            .map_err(|m| RecordingError::at(path, &c.topic, Some(t), m))?;
        let header = mcap::records::MessageHeader {
            channel_id: ids[k],
            sequence: seq[k],
            log_time: t as u64,
            publish_time: t as u64,
        };
        w.write_to_known_channel(&header, buf.as_bytes())
            .map_err(mcap_err)?;
        cursors[k] += 1;
        seq[k] += 1;
    }
    for (name, kv) in &rec.metadata {
        w.write_metadata(&mcap::records::Metadata {
            name: name.clone(),
            metadata: kv.clone(),
        })
        .map_err(mcap_err)?;
    }
    w.finish().map_err(mcap_err)?;
    Ok(w.into_inner().into_inner())
}

/// Reads and validates an MCAP recording.
pub fn read_mcap(path: &Path) -> Result<Recording, RecordingError> {
    let bytes =
        std::fs::read(path).map_err(|e| RecordingError::new(path, format!("cannot read: {e}")))?;
    from_mcap_bytes(&bytes, path)
}

/// Parses and validates MCAP bytes (`path` labels errors).
///
/// Checks: the file is complete (magic, footer, summary with chunk index);
/// every channel is a known drivebench topic with its JSON schema; the
/// required channels are present; each message is a JSON object with every
/// field of the right type and finite; per channel, times strictly increase
/// (no duplicates, nothing backwards), the spacing matches the declared rate
/// and has no gaps.
pub fn from_mcap_bytes(bytes: &[u8], path: &Path) -> Result<Recording, RecordingError> {
    let corrupt =
        |e: mcap::McapError| RecordingError::new(path, format!("truncated or corrupt MCAP: {e}"));
    let summary = mcap::read::Summary::read(bytes)
        .map_err(corrupt)?
        .ok_or_else(|| RecordingError::new(path, "MCAP file has no summary section (no index)"))?;
    if summary.chunk_indexes.is_empty() {
        return Err(RecordingError::new(path, "MCAP file has no chunk index"));
    }
    // channels, in channel-id order (deterministic)
    let mut chan_ids: Vec<u16> = summary.channels.keys().copied().collect();
    chan_ids.sort_unstable();
    let mut channels: Vec<Channel> = Vec::new();
    let mut by_id: BTreeMap<u16, usize> = BTreeMap::new();
    for id in chan_ids {
        let ch = &summary.channels[&id];
        let topic = ch.topic.as_str();
        let spec = schema::spec(topic).ok_or_else(|| {
            RecordingError::at(
                path,
                topic,
                None,
                "unknown channel (not a drivebench topic)",
            )
        })?;
        let sch = ch
            .schema
            .as_ref()
            .ok_or_else(|| RecordingError::at(path, topic, None, "channel has no schema"))?;
        if sch.name != spec.schema_name
            || sch.encoding != SCHEMA_ENCODING
            || ch.message_encoding != MESSAGE_ENCODING
        {
            return Err(RecordingError::at(
                path,
                topic,
                None,
                format!(
                    "unknown schema `{}` ({}, messages {}); expected `{}` (jsonschema, json)",
                    sch.name, sch.encoding, ch.message_encoding, spec.schema_name
                ),
            ));
        }
        if sch.data.as_ref() != spec.json_schema().as_bytes() {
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
    let stream = mcap::MessageStream::new(bytes).map_err(corrupt)?;
    let mut row = Vec::new();
    for msg in stream {
        let msg = msg.map_err(corrupt)?;
        let &k = by_id.get(&msg.channel.id).ok_or_else(|| {
            RecordingError::new(
                path,
                format!(
                    "message on channel id {} not in the summary",
                    msg.channel.id
                ),
            )
        })?;
        let c = &mut channels[k];
        let t = i64::try_from(msg.log_time)
            .map_err(|_| RecordingError::at(path, &c.topic, None, "time beyond i64 ns"))?;
        let err = |m: String| RecordingError::at(path, &c.topic, Some(t), m);
        let v: serde_json::Value = serde_json::from_slice(&msg.data)
            .map_err(|e| err(format!("message is not valid JSON: {e}")))?;
        let obj = v
            .as_object()
            .ok_or_else(|| err("message is not a JSON object".into()))?;
        row.clear();
        for f in &c.fields {
            let x = obj
                .get(&f.name)
                .ok_or_else(|| err(format!("field {} missing", f.name)))?;
            let val = match f.kind {
                FieldKind::Bool => match x.as_bool() {
                    Some(b) => f64::from(u8::from(b)),
                    None => return Err(err(format!("field {} is {x}, not a boolean", f.name))),
                },
                _ => match x.as_f64() {
                    Some(n) if n.is_finite() => n,
                    _ => {
                        return Err(err(format!(
                            "field {} is {x}, not a finite number (NaN/Inf?)",
                            f.name
                        )))
                    }
                },
            };
            row.push(val);
        }
        if obj.len() != c.fields.len() {
            return Err(err("message has fields the schema does not list".into()));
        }
        if let Some(&last) = c.times_ns.last() {
            if t == last {
                return Err(err("duplicate timestamp".into()));
            }
            if t < last {
                return Err(err(format!(
                    "timestamp goes backwards (previous {:.6} s)",
                    last as f64 * 1e-9
                )));
            }
            let dt = t - last;
            if dt * 2 > c.period_ns * 3 {
                return Err(err(format!(
                    "gap of {:.3} ms (period {:.3} ms)",
                    dt as f64 * 1e-6,
                    c.period_ns as f64 * 1e-6
                )));
            }
            if dt * 10 < c.period_ns * 9 {
                return Err(err(format!(
                    "rate mismatch: spacing {:.3} ms, declared period {:.3} ms",
                    dt as f64 * 1e-6,
                    c.period_ns as f64 * 1e-6
                )));
            }
        }
        c.times_ns.push(t);
        c.values.extend_from_slice(&row);
    }
    // metadata
    let mut metadata = BTreeMap::new();
    for idx in &summary.metadata_indexes {
        let m = mcap::read::metadata(bytes, idx).map_err(corrupt)?;
        metadata.insert(m.name, m.metadata);
    }
    Ok(Recording { channels, metadata })
}
