//! A small MCAP writer for drivebench recordings, built for speed: the
//! records of each chunk are serialised straight into one buffer (the JSON
//! message bodies too) and each chunk is then compressed in one call,
//! instead of the `mcap` crate's streaming writer, which passes every field
//! of every record through the zstd stream separately.
//!
//! The layout is the `mcap` crate's (`mcap::Writer` with chunks, message
//! indexes, chunk indexes, statistics, metadata indexes, summary offsets and
//! repeated schemas and channels in the summary): with compression off the
//! bytes are identical to that writer's (a unit test checks), and with zstd
//! only the compressed chunk payloads differ (one zstd frame per chunk, as
//! before). Deterministic: the same records give the same bytes.

use std::collections::BTreeMap;

use super::mcap_reader::{op, MAGIC};

#[inline]
fn put_u16(b: &mut Vec<u8>, v: u16) {
    b.extend_from_slice(&v.to_le_bytes());
}
#[inline]
fn put_u32(b: &mut Vec<u8>, v: u32) {
    b.extend_from_slice(&v.to_le_bytes());
}
#[inline]
fn put_u64(b: &mut Vec<u8>, v: u64) {
    b.extend_from_slice(&v.to_le_bytes());
}
fn put_str(b: &mut Vec<u8>, s: &str) {
    put_u32(b, s.len() as u32);
    b.extend_from_slice(s.as_bytes());
}
fn put_str_map(b: &mut Vec<u8>, m: &BTreeMap<String, String>) {
    let len: usize = m.iter().map(|(k, v)| 8 + k.len() + v.len()).sum();
    put_u32(b, len as u32);
    for (k, v) in m {
        put_str(b, k);
        put_str(b, v);
    }
}
fn put_id_map(b: &mut Vec<u8>, m: &BTreeMap<u16, u64>) {
    put_u32(b, (m.len() * 10) as u32);
    for (&k, &v) in m {
        put_u16(b, k);
        put_u64(b, v);
    }
}

/// Appends one record: opcode, u64 length, then what `body` writes.
fn record(b: &mut Vec<u8>, opcode: u8, body: impl FnOnce(&mut Vec<u8>)) {
    b.push(opcode);
    let len_at = b.len();
    put_u64(b, 0);
    body(b);
    let len = (b.len() - len_at - 8) as u64;
    b[len_at..len_at + 8].copy_from_slice(&len.to_le_bytes());
}

struct Schema {
    id: u16,
    name: String,
    encoding: String,
    data: Vec<u8>,
}

struct ChannelRec {
    id: u16,
    schema_id: u16,
    topic: String,
    message_encoding: String,
    metadata: BTreeMap<String, String>,
}

struct ChunkIndex {
    start: u64,
    end: u64,
    chunk_start_offset: u64,
    chunk_length: u64,
    message_index_offsets: BTreeMap<u16, u64>,
    message_index_length: u64,
    compression: &'static str,
    compressed_size: u64,
    uncompressed_size: u64,
}

/// Compression of the chunks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChunkCompression {
    /// zstd at this level, one frame per chunk.
    Zstd(i32),
    /// Stored as is (compression ""): `synth --compression none`.
    None,
    /// One LZ4 frame per chunk (MCAP "lz4"): `synth --compression lz4`.
    Lz4,
}

/// Writes an MCAP file into memory. Call [`McapWriter::add_schema`] and
/// [`McapWriter::add_channel`] first, then messages in log-time order, then
/// metadata, then [`McapWriter::finish`].
pub struct McapWriter {
    /// The bytes not yet taken ([`McapWriter::take_written`]).
    out: Vec<u8>,
    /// Bytes taken before `out`, and their CRC (of the data section).
    taken: u64,
    taken_crc: crc32fast::Hasher,
    compression: ChunkCompression,
    zstd: Option<zstd::bulk::Compressor<'static>>,
    packed: Vec<u8>,
    chunk_size: usize,
    /// The open chunk's uncompressed records (`None`: no chunk open).
    chunk: Option<Vec<u8>>,
    chunk_bounds: Option<(u64, u64)>,
    /// Message index entries (log time, offset in the chunk) of the open
    /// chunk, by channel id.
    chunk_entries: Vec<Vec<(u64, u64)>>,
    spare: Vec<u8>,
    schemas: Vec<Schema>,
    channels: Vec<ChannelRec>,
    message_counts: Vec<u64>,
    bounds: Option<(u64, u64)>,
    chunk_indexes: Vec<ChunkIndex>,
    metadata_indexes: Vec<(u64, u64, String)>,
}

impl McapWriter {
    /// A writer with empty profile and the given library string; chunks
    /// are closed once their uncompressed records exceed `chunk_size`
    /// bytes (checked before each message, as `mcap::Writer` does).
    pub fn new(library: &str, compression: ChunkCompression, chunk_size: usize) -> McapWriter {
        let mut out = Vec::with_capacity(1 << 20);
        out.extend_from_slice(MAGIC);
        record(&mut out, op::HEADER, |b| {
            put_str(b, "");
            put_str(b, library);
        });
        McapWriter {
            out,
            taken: 0,
            taken_crc: crc32fast::Hasher::new(),
            compression,
            zstd: None,
            packed: Vec::new(),
            chunk_size,
            chunk: None,
            chunk_bounds: None,
            chunk_entries: Vec::new(),
            spare: Vec::new(),
            schemas: Vec::new(),
            channels: Vec::new(),
            message_counts: Vec::new(),
            bounds: None,
            chunk_indexes: Vec::new(),
            metadata_indexes: Vec::new(),
        }
    }

    /// Reserves room for `bytes` more bytes of output (a guess of the file
    /// size saves growing the buffer step by step).
    pub fn reserve(&mut self, bytes: usize) {
        self.out.reserve(bytes);
    }

    /// The finished records written so far, taken out of the writer (a
    /// file can be written as it is made); [`McapWriter::finish`] then
    /// gives the rest. The bytes are the same, taken or not.
    pub fn take_written(&mut self) -> Vec<u8> {
        self.taken_crc.update(&self.out);
        self.taken += self.out.len() as u64;
        std::mem::take(&mut self.out)
    }

    /// The file offset the next byte written goes to.
    fn at(&self) -> u64 {
        self.taken + self.out.len() as u64
    }

    fn open_chunk(&mut self) -> &mut Vec<u8> {
        if self.chunk.is_none() {
            let mut c = std::mem::take(&mut self.spare);
            c.clear();
            c.reserve(self.chunk_size + (64 << 10));
            self.chunk = Some(c);
            self.chunk_bounds = None;
        }
        self.chunk.as_mut().expect("opened above")
    }

    /// Adds a schema (written into the open chunk); identical schemas share
    /// one id. Ids count from 1.
    pub fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> u16 {
        if let Some(s) = self
            .schemas
            .iter()
            .find(|s| s.name == name && s.encoding == encoding && s.data == data)
        {
            return s.id;
        }
        let id = self.schemas.len() as u16 + 1;
        let chunk = self.open_chunk();
        record(chunk, op::SCHEMA, |b| {
            put_u16(b, id);
            put_str(b, name);
            put_str(b, encoding);
            put_u32(b, data.len() as u32);
            b.extend_from_slice(data);
        });
        self.schemas.push(Schema {
            id,
            name: name.to_string(),
            encoding: encoding.to_string(),
            data: data.to_vec(),
        });
        id
    }

    /// Adds a channel (written into the open chunk); identical channels
    /// share one id. Ids count from 1.
    pub fn add_channel(
        &mut self,
        schema_id: u16,
        topic: &str,
        message_encoding: &str,
        metadata: &BTreeMap<String, String>,
    ) -> u16 {
        if let Some(c) = self.channels.iter().find(|c| {
            c.schema_id == schema_id
                && c.topic == topic
                && c.message_encoding == message_encoding
                && &c.metadata == metadata
        }) {
            return c.id;
        }
        let id = self.channels.len() as u16 + 1;
        let chunk = self.open_chunk();
        record(chunk, op::CHANNEL, |b| {
            put_u16(b, id);
            put_u16(b, schema_id);
            put_str(b, topic);
            put_str(b, message_encoding);
            put_str_map(b, metadata);
        });
        self.channels.push(ChannelRec {
            id,
            schema_id,
            topic: topic.to_string(),
            message_encoding: message_encoding.to_string(),
            metadata: metadata.clone(),
        });
        self.message_counts.push(0);
        self.chunk_entries.push(Vec::new());
        id
    }

    /// Writes one message on `channel_id` (from [`McapWriter::add_channel`])
    /// with log and publish time `time`; `body` appends the message data.
    #[inline]
    pub fn message<E>(
        &mut self,
        channel_id: u16,
        sequence: u32,
        time: u64,
        body: impl FnOnce(&mut Vec<u8>) -> Result<(), E>,
    ) -> Result<(), E> {
        let k = usize::from(channel_id) - 1;
        self.bounds = Some(match self.bounds {
            None => (time, time),
            Some((a, b)) => (a.min(time), b.max(time)),
        });
        self.message_counts[k] += 1;
        if self
            .chunk
            .as_ref()
            .is_some_and(|c| c.len() > self.chunk_size)
        {
            self.finish_chunk();
        }
        self.open_chunk();
        self.chunk_bounds = Some(match self.chunk_bounds {
            None => (time, time),
            Some((a, b)) => (a.min(time), b.max(time)),
        });
        let chunk = self.chunk.as_mut().expect("opened above");
        self.chunk_entries[k].push((time, chunk.len() as u64));
        chunk.push(op::MESSAGE);
        let len_at = chunk.len();
        put_u64(chunk, 0);
        put_u16(chunk, channel_id);
        put_u32(chunk, sequence);
        put_u64(chunk, time);
        put_u64(chunk, time);
        body(chunk)?;
        let len = (chunk.len() - len_at - 8) as u64;
        chunk[len_at..len_at + 8].copy_from_slice(&len.to_le_bytes());
        Ok(())
    }

    /// Compresses and writes out the open chunk, then its message indexes.
    fn finish_chunk(&mut self) {
        let Some(chunk) = self.chunk.take() else {
            return;
        };
        let crc = crc32fast::hash(&chunk);
        let (compression, data): (&'static str, &[u8]) = match self.compression {
            ChunkCompression::None => ("", &chunk),
            ChunkCompression::Zstd(level) => {
                let z = self.zstd.get_or_insert_with(|| {
                    zstd::bulk::Compressor::new(level).expect("zstd context")
                });
                self.packed.clear();
                self.packed
                    .reserve(zstd::zstd_safe::compress_bound(chunk.len()));
                z.compress_to_buffer(&chunk, &mut self.packed)
                    .expect("the buffer holds the compress bound");
                ("zstd", &self.packed)
            }
            ChunkCompression::Lz4 => {
                use std::io::Write;
                self.packed.clear();
                let mut frame =
                    lz4_flex::frame::FrameEncoder::new(std::mem::take(&mut self.packed));
                frame
                    .write_all(&chunk)
                    .expect("writing into memory does not fail");
                self.packed = frame.finish().expect("writing into memory does not fail");
                ("lz4", &self.packed)
            }
        };
        let (start, end) = self.chunk_bounds.unwrap_or((0, 0));
        let chunk_start_offset = self.at();
        let base = self.taken;
        let out = &mut self.out;
        record(out, op::CHUNK, |b| {
            put_u64(b, start);
            put_u64(b, end);
            put_u64(b, chunk.len() as u64);
            put_u32(b, crc);
            put_str(b, compression);
            put_u64(b, data.len() as u64);
            b.extend_from_slice(data);
        });
        let data_end = base + out.len() as u64;
        let mut message_index_offsets = BTreeMap::new();
        for (k, entries) in self.chunk_entries.iter_mut().enumerate() {
            if entries.is_empty() {
                continue;
            }
            let id = k as u16 + 1;
            message_index_offsets.insert(id, base + out.len() as u64);
            record(out, op::MESSAGE_INDEX, |b| {
                put_u16(b, id);
                put_u32(b, (entries.len() * 16) as u32);
                for &(t, o) in entries.iter() {
                    put_u64(b, t);
                    put_u64(b, o);
                }
            });
            entries.clear();
        }
        self.chunk_indexes.push(ChunkIndex {
            start,
            end,
            chunk_start_offset,
            chunk_length: data_end - chunk_start_offset,
            message_index_offsets,
            message_index_length: base + out.len() as u64 - data_end,
            compression,
            compressed_size: data.len() as u64,
            uncompressed_size: chunk.len() as u64,
        });
        self.spare = chunk;
    }

    /// Writes a metadata record (after closing the open chunk).
    pub fn metadata(&mut self, name: &str, metadata: &BTreeMap<String, String>) {
        self.finish_chunk();
        let offset = self.at();
        record(&mut self.out, op::METADATA, |b| {
            put_str(b, name);
            put_str_map(b, metadata);
        });
        let length = self.at() - offset;
        self.metadata_indexes
            .push((offset, length, name.to_string()));
    }

    /// Closes the data section and writes the summary, footer and magic:
    /// the bytes not taken yet.
    pub fn finish(mut self) -> Vec<u8> {
        self.finish_chunk();
        let mut crc = self.taken_crc.clone();
        crc.update(&self.out);
        let data_crc = crc.finalize();
        let base = self.taken;
        let out = &mut self.out;
        record(out, op::DATA_END, |b| put_u32(b, data_crc));
        let summary_start = base + out.len() as u64;
        let mut offsets: Vec<(u8, u64, u64)> = Vec::new();
        let mut group = |out: &mut Vec<u8>, opcode: u8, start: u64| {
            offsets.push((opcode, start, base + out.len() as u64 - start));
        };
        if !self.schemas.is_empty() {
            let start = base + out.len() as u64;
            for s in &self.schemas {
                record(out, op::SCHEMA, |b| {
                    put_u16(b, s.id);
                    put_str(b, &s.name);
                    put_str(b, &s.encoding);
                    put_u32(b, s.data.len() as u32);
                    b.extend_from_slice(&s.data);
                });
            }
            group(out, op::SCHEMA, start);
        }
        if !self.channels.is_empty() {
            let start = base + out.len() as u64;
            for c in &self.channels {
                record(out, op::CHANNEL, |b| {
                    put_u16(b, c.id);
                    put_u16(b, c.schema_id);
                    put_str(b, &c.topic);
                    put_str(b, &c.message_encoding);
                    put_str_map(b, &c.metadata);
                });
            }
            group(out, op::CHANNEL, start);
        }
        {
            let start = base + out.len() as u64;
            let counts: BTreeMap<u16, u64> = self
                .message_counts
                .iter()
                .enumerate()
                .filter(|(_, &n)| n > 0)
                .map(|(k, &n)| (k as u16 + 1, n))
                .collect();
            let (t0, t1) = self.bounds.unwrap_or((0, 0));
            record(out, op::STATISTICS, |b| {
                put_u64(b, counts.values().sum());
                put_u16(b, self.schemas.len() as u16);
                put_u32(b, self.channels.len() as u32);
                put_u32(b, 0); // attachments
                put_u32(b, self.metadata_indexes.len() as u32);
                put_u32(b, self.chunk_indexes.len() as u32);
                put_u64(b, t0);
                put_u64(b, t1);
                put_id_map(b, &counts);
            });
            group(out, op::STATISTICS, start);
        }
        if !self.chunk_indexes.is_empty() {
            let start = base + out.len() as u64;
            for c in &self.chunk_indexes {
                record(out, op::CHUNK_INDEX, |b| {
                    put_u64(b, c.start);
                    put_u64(b, c.end);
                    put_u64(b, c.chunk_start_offset);
                    put_u64(b, c.chunk_length);
                    put_id_map(b, &c.message_index_offsets);
                    put_u64(b, c.message_index_length);
                    put_str(b, c.compression);
                    put_u64(b, c.compressed_size);
                    put_u64(b, c.uncompressed_size);
                });
            }
            group(out, op::CHUNK_INDEX, start);
        }
        if !self.metadata_indexes.is_empty() {
            let start = base + out.len() as u64;
            for (offset, length, name) in &self.metadata_indexes {
                record(out, op::METADATA_INDEX, |b| {
                    put_u64(b, *offset);
                    put_u64(b, *length);
                    put_str(b, name);
                });
            }
            group(out, op::METADATA_INDEX, start);
        }
        let summary_offset_start = base + out.len() as u64;
        for &(opcode, start, length) in &offsets {
            record(out, op::SUMMARY_OFFSET, |b| {
                b.push(opcode);
                put_u64(b, start);
                put_u64(b, length);
            });
        }
        out.push(op::FOOTER);
        put_u64(out, 20);
        put_u64(out, summary_start);
        put_u64(out, summary_offset_start);
        let summary_crc = crc32fast::hash(&out[(summary_start - base) as usize..]);
        put_u32(out, summary_crc);
        out.extend_from_slice(MAGIC);
        self.out
    }
}
