//! A strict MCAP reader: the container layer of [`super::from_mcap_bytes`].
//!
//! A gate must never replay a corrupted file, so this reader trusts nothing
//! it reads (MCAP format: <https://mcap.dev/spec>):
//!
//! - every CRC is verified — each chunk's (of its uncompressed records), the
//!   data section's (in `DataEnd`) and the summary's (in the `Footer`); a CRC
//!   written as 0 ("not computed") is refused, since an unchecked file could
//!   carry any corruption;
//! - every length and offset is bounded by the bytes around it before
//!   anything is allocated, and decompressed chunks are bounded both per
//!   chunk ([`MAX_CHUNK_BYTES`]) and in total (a multiple of the file size),
//!   so no input can make the reader allocate more than its size justifies;
//! - the summary (schemas, channels, statistics, chunk indexes, metadata
//!   indexes, summary offsets) and the message indexes are cross-checked
//!   against the data section, so an index can never disagree with what was
//!   replayed.
//!
//! Errors name the record and its byte offset; the caller adds the file.
//! Chunks (zstd, or lz4 frames as the mcap CLI and ros2 bag write them,
//! decoded block by block into the reused chunk buffer, [`inflate_lz4`])
//! are decompressed with one zstd context for the whole file, on a thread
//! of their own one chunk ahead of the walk ([`inflate_ahead`]),
//! which takes each chunk's records from it (or, when it stopped, at the
//! first thing not as it should be, decompresses the chunk itself and
//! gives the error). The file is walked once: the data section's
//! CRC is computed as its records are read (an uncompressed chunk's
//! records by the chunk's own CRC, a compressed chunk's record by the
//! thread that decompresses it, combined in) and verified after the
//! last; when it does not match, that is the error, whatever else the walk
//! found.

use std::collections::BTreeMap;

/// The MCAP magic, at both ends of the file.
pub const MAGIC: &[u8; 8] = &[0x89, b'M', b'C', b'A', b'P', 0x30, b'\r', b'\n'];

/// The largest chunk (uncompressed) the reader accepts. drivebench writes
/// chunks of about 4 MiB; stock writers default to 768 KiB–4 MiB.
pub const MAX_CHUNK_BYTES: u64 = 64 << 20;

/// The decompressed records of a file may not exceed this multiple of the
/// file's size (or [`MIN_BUDGET`] for a tiny file), so a file can never make
/// the reader allocate more than its size justifies. The shipped corpus
/// compresses about 4.4×.
pub const MAX_EXPANSION: u64 = 64;

/// The decompression budget of a file smaller than `MIN_BUDGET / MAX_EXPANSION`.
pub const MIN_BUDGET: u64 = 1 << 20;

/// MCAP opcodes (the spec's, as `mcap::records::op`); the writer uses them too.
pub(super) mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const ATTACHMENT: u8 = 0x09;
    pub const ATTACHMENT_INDEX: u8 = 0x0A;
    pub const STATISTICS: u8 = 0x0B;
    pub const METADATA: u8 = 0x0C;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const SUMMARY_OFFSET: u8 = 0x0E;
    pub const DATA_END: u8 = 0x0F;
}

/// The record's name, for messages.
fn record_name(opcode: u8) -> String {
    let name = match opcode {
        op::HEADER => "Header",
        op::FOOTER => "Footer",
        op::SCHEMA => "Schema",
        op::CHANNEL => "Channel",
        op::MESSAGE => "Message",
        op::CHUNK => "Chunk",
        op::MESSAGE_INDEX => "MessageIndex",
        op::CHUNK_INDEX => "ChunkIndex",
        op::ATTACHMENT => "Attachment",
        op::ATTACHMENT_INDEX => "AttachmentIndex",
        op::STATISTICS => "Statistics",
        op::METADATA => "Metadata",
        op::METADATA_INDEX => "MetadataIndex",
        op::SUMMARY_OFFSET => "SummaryOffset",
        op::DATA_END => "DataEnd",
        _ => return format!("unknown record (opcode 0x{opcode:02x})"),
    };
    name.to_string()
}

/// A schema record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SchemaRecord {
    pub id: u16,
    pub name: String,
    pub encoding: String,
    pub data: Vec<u8>,
}

/// A channel record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelRecord {
    pub id: u16,
    pub schema_id: u16,
    pub topic: String,
    pub message_encoding: String,
    pub metadata: BTreeMap<String, String>,
}

/// The schemas and channels a file declares, and its metadata records,
/// taken from the (CRC-checked) summary; the data section must declare the
/// same before its messages.
#[derive(Debug, Default)]
pub struct Declarations {
    pub schemas: BTreeMap<u16, SchemaRecord>,
    pub channels: BTreeMap<u16, ChannelRecord>,
}

/// One message, borrowed from the chunk being read.
#[derive(Debug, Clone, Copy)]
pub struct Message<'a> {
    pub channel_id: u16,
    pub log_time: u64,
    pub data: &'a [u8],
}

/// What a reader's callback may fail with: a container fault (a string
/// naming record and offset) or the caller's own error, passed through.
#[derive(Debug)]
pub enum ReadError<E> {
    Container(String),
    Caller(E),
}

impl<E> From<String> for ReadError<E> {
    fn from(s: String) -> Self {
        ReadError::Container(s)
    }
}

/// A bounded little-endian cursor over one record's body. Every read checks
/// the bytes left, so a length field can never reach past its record.
struct Body<'a> {
    bytes: &'a [u8],
    pos: usize,
    /// File offset of the record (for messages) and its name.
    offset: u64,
    record: u8,
}

impl<'a> Body<'a> {
    fn new(bytes: &'a [u8], offset: u64, record: u8) -> Self {
        Body {
            bytes,
            pos: 0,
            offset,
            record,
        }
    }

    fn fault(&self, what: &str) -> String {
        format!(
            "{} at byte {}: {what} (corrupt)",
            record_name(self.record),
            self.offset
        )
    }

    #[inline]
    fn take(&mut self, n: u64, what: &str) -> Result<&'a [u8], String> {
        let left = (self.bytes.len() - self.pos) as u64;
        if n > left {
            return Err(self.short(n, left, what));
        }
        let n = n as usize;
        let s = &self.bytes[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    #[cold]
    #[inline(never)]
    fn short(&self, n: u64, left: u64, what: &str) -> String {
        self.fault(&format!(
            "{what} needs {n} bytes, the record has {left} left"
        ))
    }

    fn u8(&mut self, what: &str) -> Result<u8, String> {
        Ok(self.take(1, what)?[0])
    }
    #[inline]
    fn u16(&mut self, what: &str) -> Result<u16, String> {
        let b = self.take(2, what)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }
    #[inline]
    fn u32(&mut self, what: &str) -> Result<u32, String> {
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes(b.try_into().expect("4 bytes")))
    }
    #[inline]
    fn u64(&mut self, what: &str) -> Result<u64, String> {
        let b = self.take(8, what)?;
        Ok(u64::from_le_bytes(b.try_into().expect("8 bytes")))
    }
    fn bytes32(&mut self, what: &str) -> Result<&'a [u8], String> {
        let n = self.u32(what)?;
        self.take(u64::from(n), what)
    }
    fn string(&mut self, what: &str) -> Result<String, String> {
        let b = self.bytes32(what)?;
        std::str::from_utf8(b)
            .map(str::to_string)
            .map_err(|_| self.fault(&format!("{what} is not UTF-8")))
    }
    /// A `map<string, string>`; a repeated key is refused.
    fn string_map(&mut self, what: &str) -> Result<BTreeMap<String, String>, String> {
        let b = self.bytes32(what)?;
        let mut inner = Body::new(b, self.offset, self.record);
        let mut m = BTreeMap::new();
        while !inner.at_end() {
            let k = inner.string(what)?;
            let v = inner.string(what)?;
            if m.insert(k.clone(), v).is_some() {
                return Err(self.fault(&format!("{what} repeats the key `{k}`")));
            }
        }
        Ok(m)
    }
    /// A `map<u16, u64>`; a repeated key is refused.
    fn id_map(&mut self, what: &str) -> Result<BTreeMap<u16, u64>, String> {
        let b = self.bytes32(what)?;
        if b.len() % 10 != 0 {
            return Err(self.fault(&format!("{what} is {} bytes, not pairs", b.len())));
        }
        let mut m = BTreeMap::new();
        for pair in b.chunks_exact(10) {
            let k = u16::from_le_bytes([pair[0], pair[1]]);
            let v = u64::from_le_bytes(pair[2..].try_into().expect("8 bytes"));
            if m.insert(k, v).is_some() {
                return Err(self.fault(&format!("{what} repeats channel id {k}")));
            }
        }
        Ok(m)
    }
    fn at_end(&self) -> bool {
        self.pos == self.bytes.len()
    }
    /// The record must have been read to its end (no trailing bytes that
    /// a reader would silently skip).
    fn end(self) -> Result<(), String> {
        if self.at_end() {
            Ok(())
        } else {
            Err(self.fault(&format!(
                "{} unread bytes at the end of the record",
                self.bytes.len() - self.pos
            )))
        }
    }
}

/// One record of a record stream: opcode, body, and the file offset of its
/// opcode.
struct Record<'a> {
    opcode: u8,
    body: &'a [u8],
    offset: u64,
}

/// Splits a byte range into records, bounding every length by the range.
struct Records<'a> {
    bytes: &'a [u8],
    pos: usize,
    /// File offset of `bytes[0]`.
    base: u64,
    /// What the range is, for messages.
    what: &'static str,
}

impl<'a> Records<'a> {
    fn new(bytes: &'a [u8], base: u64, what: &'static str) -> Self {
        Records {
            bytes,
            pos: 0,
            base,
            what,
        }
    }

    fn offset(&self) -> u64 {
        self.base + self.pos as u64
    }

    /// The next record, or None at the end of the range.
    #[inline]
    fn next_record(&mut self) -> Result<Option<Record<'a>>, String> {
        match self.next_whole() {
            Some(r) => Ok(Some(r)),
            None => self.next_record_slow(),
        }
    }

    /// The next record when one is there whole, the usual case read at
    /// once; None at the end of the range or at a fault, which
    /// [`Records::next_record_slow`] then tells apart and says what is
    /// wrong (a walk asking this first keeps the record out of a result
    /// merged with the error, in registers).
    #[inline(always)]
    fn next_whole(&mut self) -> Option<Record<'a>> {
        let head = self.bytes.get(self.pos..self.pos + 9)?;
        let len = u64::from_le_bytes(head[1..9].try_into().expect("8 bytes"));
        let start = self.pos + 9;
        if len > (self.bytes.len() - start) as u64 {
            return None;
        }
        let end = start + len as usize;
        let offset = self.offset();
        self.pos = end;
        Some(Record {
            opcode: head[0],
            body: &self.bytes[start..end],
            offset,
        })
    }

    #[cold]
    #[inline(never)]
    fn next_record_slow(&mut self) -> Result<Option<Record<'a>>, String> {
        let left = self.bytes.len() - self.pos;
        if left == 0 {
            return Ok(None);
        }
        let offset = self.offset();
        if left < 9 {
            return Err(format!(
                "{} at byte {offset}: {left} bytes left, too few for a record header (truncated or corrupt)",
                self.what
            ));
        }
        let opcode = self.bytes[self.pos];
        let len = u64::from_le_bytes(
            self.bytes[self.pos + 1..self.pos + 9]
                .try_into()
                .expect("8 bytes"),
        );
        let room = (left - 9) as u64;
        Err(format!(
            "{} at byte {offset} ({}): length {len} runs past the end of the {} ({room} bytes left) (truncated or corrupt)",
            self.what,
            record_name(opcode),
            self.what
        ))
    }
}

fn parse_schema(r: &Record) -> Result<SchemaRecord, String> {
    let mut b = Body::new(r.body, r.offset, r.opcode);
    let s = SchemaRecord {
        id: b.u16("id")?,
        name: b.string("name")?,
        encoding: b.string("encoding")?,
        data: b.bytes32("data")?.to_vec(),
    };
    b.end()?;
    if s.id == 0 {
        return Err(format!(
            "Schema at byte {}: id 0 is reserved (corrupt)",
            r.offset
        ));
    }
    Ok(s)
}

fn parse_channel(r: &Record) -> Result<ChannelRecord, String> {
    let mut b = Body::new(r.body, r.offset, r.opcode);
    let c = ChannelRecord {
        id: b.u16("id")?,
        schema_id: b.u16("schema id")?,
        topic: b.string("topic")?,
        message_encoding: b.string("message encoding")?,
        metadata: b.string_map("metadata")?,
    };
    b.end()?;
    Ok(c)
}

/// A message record's fields: its channel, log time and data (the
/// sequence and publish time are not read).
#[inline]
fn parse_message<'a>(r: &Record<'a>) -> Result<Message<'a>, String> {
    // channel id (2), sequence (4), log time (8), publish time (8)
    match r.body.split_at_checked(22) {
        Some((head, data)) => Ok(Message {
            channel_id: u16::from_le_bytes([head[0], head[1]]),
            log_time: u64::from_le_bytes(head[6..14].try_into().expect("8 bytes")),
            data,
        }),
        None => Err(short_message(r)),
    }
}

/// Why a message record is too short, naming the first field it lacks.
#[cold]
#[inline(never)]
fn short_message(r: &Record) -> String {
    let mut b = Body::new(r.body, r.offset, r.opcode);
    let short = b
        .u16("channel id")
        .and_then(|_| b.u32("sequence"))
        .and_then(|_| b.u64("log time"))
        .and_then(|_| b.u64("publish time"));
    short
        .err()
        .unwrap_or_else(|| b.fault("message record too short"))
}

/// A chunk index as read from the summary.
#[derive(Debug, Clone, PartialEq, Eq)]
struct ChunkIndex {
    start: u64,
    end: u64,
    chunk_start_offset: u64,
    chunk_length: u64,
    message_index_offsets: BTreeMap<u16, u64>,
    message_index_length: u64,
    compression: String,
    compressed_size: u64,
    uncompressed_size: u64,
}

fn parse_chunk_index(r: &Record) -> Result<ChunkIndex, String> {
    let mut b = Body::new(r.body, r.offset, r.opcode);
    let c = ChunkIndex {
        start: b.u64("message start time")?,
        end: b.u64("message end time")?,
        chunk_start_offset: b.u64("chunk start offset")?,
        chunk_length: b.u64("chunk length")?,
        message_index_offsets: b.id_map("message index offsets")?,
        message_index_length: b.u64("message index length")?,
        compression: b.string("compression")?,
        compressed_size: b.u64("compressed size")?,
        uncompressed_size: b.u64("uncompressed size")?,
    };
    b.end()?;
    Ok(c)
}

#[derive(Debug, PartialEq, Eq, Default)]
struct Statistics {
    message_count: u64,
    schema_count: u16,
    channel_count: u32,
    attachment_count: u32,
    metadata_count: u32,
    chunk_count: u32,
    message_start_time: u64,
    message_end_time: u64,
    channel_message_counts: BTreeMap<u16, u64>,
}

fn parse_statistics(r: &Record) -> Result<Statistics, String> {
    let mut b = Body::new(r.body, r.offset, r.opcode);
    let s = Statistics {
        message_count: b.u64("message count")?,
        schema_count: b.u16("schema count")?,
        channel_count: b.u32("channel count")?,
        attachment_count: b.u32("attachment count")?,
        metadata_count: b.u32("metadata count")?,
        chunk_count: b.u32("chunk count")?,
        message_start_time: b.u64("message start time")?,
        message_end_time: b.u64("message end time")?,
        channel_message_counts: b.id_map("channel message counts")?,
    };
    b.end()?;
    Ok(s)
}

/// What the summary section says about the data section.
///
/// The chunk indexes are parsed (and so checked) when the summary is read,
/// but not held: one per chunk, they grew with the drive (a `ChunkIndex`
/// with its map and string for each of a 4 h drive's 1,255 chunks, twice,
/// with the data section's own). The walk reads them again from the file
/// one at a time ([`ChunkIndexes`]), each as its chunk is met.
#[derive(Default)]
struct Summary<'a> {
    decl: Declarations,
    statistics: Option<(u64, Statistics)>,
    /// How many chunk indexes, and how many of them for compressed chunks.
    chunk_indexes: usize,
    compressed_chunks: usize,
    /// The summary's records (its offset section excluded) and the file
    /// offset of their first byte.
    records: (&'a [u8], u64),
    /// (index record offset, metadata offset, metadata length, name)
    metadata_indexes: Vec<(u64, u64, u64, String)>,
    attachment_indexes: u64,
}

/// The footer: where the summary and its offsets start, and the summary
/// CRC. Returns (summary_start, summary_offset_start, footer offset).
fn footer(bytes: &[u8]) -> Result<(u64, u64, usize), String> {
    const FOOTER_LEN: usize = 1 + 8 + 20;
    let n = bytes.len();
    if n < 8 || &bytes[..8] != MAGIC {
        return Err(format!(
            "not an MCAP file: {n} bytes, no MCAP magic at the start"
        ));
    }
    if n < 8 + FOOTER_LEN + 8 || &bytes[n - 8..] != MAGIC {
        return Err(format!(
            "truncated MCAP file: {n} bytes, no closing magic at the end (an interrupted write, or bytes appended after the end)"
        ));
    }
    let at = n - 8 - FOOTER_LEN;
    let mut rec = Records::new(&bytes[at..n - 8], at as u64, "Footer");
    let r = rec.next_record()?.expect("29 bytes are there");
    if r.opcode != op::FOOTER || r.body.len() != 20 {
        return Err(format!(
            "truncated MCAP file: no Footer record before the closing magic (byte {at})"
        ));
    }
    let mut b = Body::new(r.body, r.offset, r.opcode);
    let summary_start = b.u64("summary start")?;
    let summary_offset_start = b.u64("summary offset start")?;
    let crc = b.u32("summary CRC")?;
    let at64 = at as u64;
    if summary_start == 0 {
        return Err(format!(
            "Footer at byte {at}: the file has no summary section (no index); rewrite it with a writer that emits one (e.g. `mcap recover`)"
        ));
    }
    if summary_start < 8 || summary_start > at64 {
        return Err(format!(
            "Footer at byte {at}: summary start {summary_start} is outside the file's records (8..{at}) (corrupt)"
        ));
    }
    if summary_offset_start != 0
        && (summary_offset_start < summary_start || summary_offset_start > at64)
    {
        return Err(format!(
            "Footer at byte {at}: summary offset start {summary_offset_start} is outside the summary ({summary_start}..{at}) (corrupt)"
        ));
    }
    if crc == 0 {
        return Err(format!(
            "Footer at byte {at}: summary CRC is 0 (not computed): drivebench only reads files whose every CRC can be checked"
        ));
    }
    // The CRC covers the summary up to and including summary_offset_start.
    let covered = &bytes[summary_start as usize..at + 1 + 8 + 16];
    let computed = crc32fast::hash(covered);
    if computed != crc {
        return Err(format!(
            "Footer at byte {at}: summary CRC mismatch (stored 0x{crc:08x}, computed 0x{computed:08x}): the summary section (bytes {summary_start}..{at}) is corrupt"
        ));
    }
    Ok((summary_start, summary_offset_start, at))
}

fn read_summary(
    bytes: &[u8],
    start: u64,
    offsets_start: u64,
    end: usize,
) -> Result<Summary<'_>, String> {
    let records_end = if offsets_start == 0 {
        end
    } else {
        offsets_start as usize
    };
    let mut s = Summary {
        records: (&bytes[start as usize..records_end], start),
        ..Summary::default()
    };
    let mut groups: Vec<(u8, u64, u64)> = Vec::new(); // (opcode, first offset, end offset)
    let mut recs = Records::new(
        &bytes[start as usize..records_end],
        start,
        "summary section",
    );
    while let Some(r) = recs.next_record()? {
        match groups.last_mut() {
            Some(g) if g.0 == r.opcode => g.2 = recs.offset(),
            _ => groups.push((r.opcode, r.offset, recs.offset())),
        }
        match r.opcode {
            op::SCHEMA => {
                let sch = parse_schema(&r)?;
                if s.decl.schemas.insert(sch.id, sch).is_some() {
                    return Err(format!(
                        "Schema at byte {}: a second schema with the same id in the summary (corrupt)",
                        r.offset
                    ));
                }
            }
            op::CHANNEL => {
                let c = parse_channel(&r)?;
                if s.decl.channels.insert(c.id, c).is_some() {
                    return Err(format!(
                        "Channel at byte {}: a second channel with the same id in the summary (corrupt)",
                        r.offset
                    ));
                }
            }
            op::STATISTICS => {
                if s.statistics.is_some() {
                    return Err(format!(
                        "Statistics at byte {}: a second Statistics record (corrupt)",
                        r.offset
                    ));
                }
                s.statistics = Some((r.offset, parse_statistics(&r)?));
            }
            op::CHUNK_INDEX => {
                let ix = parse_chunk_index(&r)?;
                s.chunk_indexes += 1;
                s.compressed_chunks += usize::from(!ix.compression.is_empty());
            }
            op::METADATA_INDEX => {
                let mut b = Body::new(r.body, r.offset, r.opcode);
                let offset = b.u64("offset")?;
                let length = b.u64("length")?;
                let name = b.string("name")?;
                b.end()?;
                s.metadata_indexes.push((r.offset, offset, length, name));
            }
            op::ATTACHMENT_INDEX => s.attachment_indexes += 1,
            other => {
                return Err(format!(
                    "{} at byte {}: not a summary record (corrupt)",
                    record_name(other),
                    r.offset
                ))
            }
        }
    }
    if offsets_start != 0 {
        let mut recs = Records::new(
            &bytes[offsets_start as usize..end],
            offsets_start,
            "summary offset section",
        );
        let mut listed = Vec::new();
        while let Some(r) = recs.next_record()? {
            if r.opcode != op::SUMMARY_OFFSET {
                return Err(format!(
                    "{} at byte {}: only SummaryOffset records belong in the summary offset section (corrupt)",
                    record_name(r.opcode),
                    r.offset
                ));
            }
            let mut b = Body::new(r.body, r.offset, r.opcode);
            let g = (
                b.u8("group opcode")?,
                b.u64("group start")?,
                b.u64("group length")?,
            );
            b.end()?;
            let matches = groups
                .iter()
                .any(|&(opc, a, z)| opc == g.0 && a == g.1 && z.checked_sub(a) == Some(g.2));
            if !matches {
                return Err(format!(
                    "SummaryOffset at byte {}: group {} at byte {} ({} bytes) is not a group of the summary (corrupt)",
                    r.offset,
                    record_name(g.0),
                    g.1,
                    g.2
                ));
            }
            listed.push(g.0);
        }
        if let Some(g) = groups.iter().find(|g| !listed.contains(&g.0)) {
            return Err(format!(
                "summary section: the {} group at byte {} has no SummaryOffset (corrupt)",
                record_name(g.0),
                g.1
            ));
        }
    }
    Ok(s)
}

/// The summary's chunk indexes, parsed again from the file one at a time,
/// in the summary's order (see [`Summary`]).
struct ChunkIndexes<'a> {
    recs: Records<'a>,
}

impl<'a> ChunkIndexes<'a> {
    fn of(summary: &Summary<'a>) -> Self {
        let (bytes, start) = summary.records;
        ChunkIndexes {
            recs: Records::new(bytes, start, "summary section"),
        }
    }

    /// The next chunk index and its record's offset.
    fn next(&mut self) -> Result<Option<(u64, ChunkIndex)>, String> {
        while let Some(r) = self.recs.next_record()? {
            if r.opcode == op::CHUNK_INDEX {
                return Ok(Some((r.offset, parse_chunk_index(&r)?)));
            }
        }
        Ok(None)
    }
}

/// What the data section held, to cross-check the summary against.
#[derive(Default)]
struct Seen {
    schemas: BTreeMap<u16, SchemaRecord>,
    channels: BTreeMap<u16, ChannelRecord>,
    /// How many chunks, and the first whose index in the summary (at the
    /// same place in the summary's order) does not describe it: (the
    /// index record's offset, the chunk's). Each chunk is compared as it
    /// is met and not kept; the error waits for [`cross_check`], where the
    /// summary's chunk indexes were compared after the walk (the errors
    /// are the same, in the same order).
    chunks: u64,
    chunk_mismatch: Option<(u64, u64)>,
    metadata: Vec<(u64, u64, String)>,
    /// Messages by channel id so far; `None` for an id not defined yet
    /// (indexed by id: no map lookup per message).
    message_counts: Vec<Option<u64>>,
    bounds: Option<(u64, u64)>,
    attachments: u64,
}

impl Seen {
    /// A chunk met, with its message indexes (`chunk`), compared with the
    /// summary's next chunk index.
    fn chunk(&mut self, mut chunk: ChunkIndex, indexes: &mut ChunkIndexes) -> Result<(), String> {
        self.chunks += 1;
        if self.chunk_mismatch.is_some() {
            return Ok(());
        }
        let Some((at, ix)) = indexes.next()? else {
            return Ok(());
        };
        if ix.message_index_offsets.is_empty() && ix.message_index_length == 0 {
            chunk.message_index_offsets.clear();
            chunk.message_index_length = 0;
        }
        if ix != chunk {
            self.chunk_mismatch = Some((at, chunk.chunk_start_offset));
        }
        Ok(())
    }

    /// A schema or channel seen again must be identical.
    fn schema(&mut self, s: SchemaRecord, offset: u64) -> Result<(), String> {
        match self.schemas.get(&s.id) {
            Some(old) if *old != s => Err(format!(
                "Schema at byte {offset}: id {} redefined differently (corrupt)",
                s.id
            )),
            Some(_) => Ok(()),
            None => {
                self.schemas.insert(s.id, s);
                Ok(())
            }
        }
    }
    fn channel(&mut self, c: ChannelRecord, offset: u64) -> Result<(), String> {
        if c.schema_id != 0 && !self.schemas.contains_key(&c.schema_id) {
            return Err(format!(
                "Channel at byte {offset}: channel {} ({}) names schema {}, not defined before it (corrupt)",
                c.id, c.topic, c.schema_id
            ));
        }
        match self.channels.get(&c.id) {
            Some(old) if *old != c => Err(format!(
                "Channel at byte {offset}: id {} redefined differently (corrupt)",
                c.id
            )),
            Some(_) => Ok(()),
            None => {
                let id = usize::from(c.id);
                if self.message_counts.len() <= id {
                    self.message_counts.resize(id + 1, None);
                }
                self.message_counts[id] = Some(0);
                self.channels.insert(c.id, c);
                Ok(())
            }
        }
    }
}

/// An MCAP file whose footer and summary have been read and CRC-checked
/// (once): its declarations can be validated before any message is read
/// with [`McapFile::read_messages`].
pub struct McapFile<'a> {
    bytes: &'a [u8],
    summary: Summary<'a>,
    summary_start: u64,
    release: Option<&'a Release<'a>>,
}

/// Told the byte ranges `start..end` the reader has passed and will not
/// read again (so a mapped file's pages can be given back).
pub type Release<'r> = dyn Fn(usize, usize) + Sync + 'r;

/// Bytes per piece of the data-section CRC, released as it goes (a piece
/// is resident while it is hashed: 16 MiB pieces were half the peak RSS).
const CRC_PIECE: usize = 1 << 20;
/// Bytes of records passed between two releases.
const RELEASE_EVERY: usize = 1 << 20;

/// How far ahead of its walk a chunk's records are hashed: well inside the
/// core's L2 cache.
const CHUNK_CRC_PIECE: usize = 64 << 10;

impl<'a> McapFile<'a> {
    /// Reads the footer and the summary.
    pub fn open(bytes: &'a [u8]) -> Result<Self, String> {
        let (summary_start, offsets_start, footer_at) = footer(bytes)?;
        let summary = read_summary(bytes, summary_start, offsets_start, footer_at)?;
        Ok(McapFile {
            bytes,
            summary,
            summary_start,
            release: None,
        })
    }

    /// Tells `release` of the bytes read past (see [`Release`]).
    pub fn releasing(mut self, release: &'a Release<'a>) -> Self {
        self.release = Some(release);
        self
    }

    /// The schemas and channels the summary declares.
    pub fn declarations(&self) -> &Declarations {
        &self.summary.decl
    }
}

/// The metadata records of the file, in file order (name, key → value).
pub type MetadataRecords = Vec<(String, BTreeMap<String, String>)>;

impl McapFile<'_> {
    /// Verifies the whole file and hands every message to `on_message` in
    /// file order. Returns the metadata records. A chunk's messages reach
    /// the callback only after that chunk's CRC has been verified; the
    /// data-section CRC is computed as the records are read
    /// ([`DataCrc`]) and verified after the last: when it does not match,
    /// that is the error, whatever else the walk found (the errors are
    /// those of checking it first), but messages before may have reached
    /// the callback.
    pub fn read_messages<E>(
        &self,
        on_message: impl FnMut(Message) -> Result<(), E>,
    ) -> Result<MetadataRecords, ReadError<E>> {
        let release = self.release.unwrap_or(&|_, _| {});
        read_messages(
            self.bytes,
            self.summary_start,
            &self.summary,
            release,
            on_message,
        )
    }
}

/// The data section's CRC, computed as the records are read (the file is
/// walked once: a pass of its own first faulted a 600 s recording's
/// 141 MB in twice, and hashed an uncompressed chunk's records twice). An
/// uncompressed chunk's records are not hashed again: the chunk's own CRC
/// over them is combined in (`crc32fast::Hasher::combine`: the CRC of the
/// whole, the same value).
struct DataCrc<'a> {
    /// The section before DataEnd.
    data: &'a [u8],
    hasher: crc32fast::Hasher,
    /// The bytes hashed so far: `data[..to]`.
    to: usize,
}

impl DataCrc<'_> {
    /// The bytes up to `end` hashed.
    fn upto(&mut self, end: usize) {
        let end = end.min(self.data.len());
        if end > self.to {
            self.hasher.update(&self.data[self.to..end]);
            self.to = end;
        }
    }

    /// The `len` bytes at `from` (an uncompressed chunk's records) hashed
    /// by `crc`: the bytes before them hashed, then `crc` combined.
    fn with(&mut self, from: usize, len: usize, crc: &crc32fast::Hasher) {
        self.upto(from);
        if self.to == from && from + len <= self.data.len() {
            self.hasher.combine(crc);
            self.to = from + len;
        }
    }

    /// The CRC of the whole section, the bytes not reached hashed
    /// ([`CRC_PIECE`] at a time, `release` told of each piece).
    fn finish(mut self, release: &Release<'_>) -> u32 {
        while self.to < self.data.len() {
            let from = self.to;
            self.upto(from + CRC_PIECE);
            release(from, self.to);
        }
        self.hasher.finalize()
    }
}

fn read_messages<E>(
    bytes: &[u8],
    summary_start: u64,
    summary: &Summary,
    release: &Release<'_>,
    on_message: impl FnMut(Message) -> Result<(), E>,
) -> Result<MetadataRecords, ReadError<E>> {
    let data = &bytes[..summary_start as usize];
    // The data section ends with DataEnd, whose CRC covers everything
    // before it.
    let data_end_at = data
        .len()
        .checked_sub(13)
        .filter(|&a| a >= 8)
        .ok_or_else(|| {
            format!(
                "data section: {} bytes, too short for a DataEnd record (corrupt)",
                data.len()
            )
        })?;
    if data[data_end_at] != op::DATA_END
        || data[data_end_at + 1..data_end_at + 9] != 4u64.to_le_bytes()
    {
        return Err(format!(
            "data section: no DataEnd record just before the summary (byte {data_end_at}) (truncated or corrupt)"
        )
        .into());
    }
    let stored = u32::from_le_bytes(data[data_end_at + 9..].try_into().expect("4 bytes"));
    if stored == 0 {
        return Err(format!(
            "DataEnd at byte {data_end_at}: data section CRC is 0 (not computed): drivebench only reads files whose every CRC can be checked"
        )
        .into());
    }
    let mut crc = DataCrc {
        data: &data[..data_end_at],
        hasher: crc32fast::Hasher::new(),
        to: 0,
    };
    let budget = MIN_BUDGET.max((bytes.len() as u64).saturating_mul(MAX_EXPANSION));
    // compressed chunks are decompressed on a thread of their own, the
    // next while the walk reads one (a JSON recording's decompression was
    // a third of the reader thread's time)
    let compressed = summary.compressed_chunks;
    let walked = std::thread::scope(|s| {
        let ahead = (compressed > 1).then(|| {
            let (tx, rx) = std::sync::mpsc::sync_channel(0);
            let (back, spent) = std::sync::mpsc::channel();
            s.spawn(move || inflate_ahead(data, data_end_at, budget, tx, spent, release));
            Ahead {
                rx,
                back,
                pending: None,
            }
        });
        walk(
            &data[..data_end_at],
            budget,
            summary,
            release,
            &mut crc,
            ahead,
            on_message,
        )
    });
    let computed = crc.finish(release);
    if computed != stored {
        return Err(format!(
            "DataEnd at byte {data_end_at}: data section CRC mismatch (stored 0x{stored:08x}, computed 0x{computed:08x}): bytes 0..{data_end_at} are corrupt"
        )
        .into());
    }
    walked
}

/// The data section's records (`data`, up to DataEnd) checked in order,
/// every message handed to `on_message`, `crc` fed each record as it is
/// read.
fn walk<E>(
    data: &[u8],
    budget: u64,
    summary: &Summary,
    release: &Release<'_>,
    crc: &mut DataCrc<'_>,
    ahead: Option<Ahead>,
    mut on_message: impl FnMut(Message) -> Result<(), E>,
) -> Result<MetadataRecords, ReadError<E>> {
    let mut inflated = 0u64;
    let mut seen = Seen::default();
    let mut indexes = ChunkIndexes::of(summary);
    let mut metadata = Vec::new();
    let mut scratch = ChunkScratch {
        ahead,
        ..ChunkScratch::default()
    };
    let mut recs = Records::new(&data[8..], 8, "data section");
    let mut first = true;
    let mut owed: Option<OwedIndexes> = None;
    // the records passed are given back every RELEASE_EVERY bytes
    let mut released_to = 0usize;
    while let Some(r) = recs.next_record()? {
        let at = r.offset as usize;
        let end = at + 9 + r.body.len();
        if r.opcode != op::CHUNK {
            crc.upto(end);
        }
        if at - released_to >= RELEASE_EVERY {
            release(released_to, at);
            released_to = at;
        }
        if first {
            if r.opcode != op::HEADER {
                return Err(format!(
                    "{} at byte 8: the file must begin with a Header record (corrupt)",
                    record_name(r.opcode)
                )
                .into());
            }
            let mut b = Body::new(r.body, r.offset, r.opcode);
            b.string("profile")?;
            b.string("library")?;
            b.end()?;
            first = false;
            continue;
        }
        if r.opcode != op::MESSAGE_INDEX {
            if let Some(o) = owed.take() {
                chunk_done(o, &mut seen, &mut indexes)?;
            }
        }
        match r.opcode {
            op::HEADER => {
                return Err(
                    format!("Header at byte {}: a second Header (corrupt)", r.offset).into(),
                )
            }
            op::SCHEMA => seen.schema(parse_schema(&r)?, r.offset)?,
            op::CHANNEL => seen.channel(parse_channel(&r)?, r.offset)?,
            op::MESSAGE => {
                let m = parse_message(&r)?;
                note_message(&mut seen, &m, r.offset)?;
                on_message(m).map_err(ReadError::Caller)?;
            }
            op::CHUNK => {
                let (index, per_channel, records) = read_chunk(
                    &r,
                    &mut seen,
                    &mut scratch,
                    &mut inflated,
                    budget,
                    &mut on_message,
                )?;
                if let Some((from, len, h)) = records {
                    crc.with(from - data.as_ptr() as usize, len, &h);
                }
                crc.upto(end);
                // the chunk's pages given back as soon as it is walked
                release(released_to, end);
                released_to = end;
                owed = Some(OwedIndexes {
                    chunk_at: r.offset,
                    channels: per_channel,
                    indexed: 0,
                    index,
                });
            }
            op::MESSAGE_INDEX => {
                let Some(o) = owed.as_mut() else {
                    return Err(format!(
                        "MessageIndex at byte {}: not after a chunk (corrupt)",
                        r.offset
                    )
                    .into());
                };
                check_message_index(&r, o.chunk_at, &mut o.channels, &mut scratch.spent)?;
                o.indexed += 1;
                o.index
                    .message_index_offsets
                    .insert(channel_of(&r)?, r.offset);
                o.index.message_index_length += r.body.len() as u64 + 9;
            }
            op::METADATA => {
                let mut b = Body::new(r.body, r.offset, r.opcode);
                let name = b.string("name")?;
                let map = b.string_map("metadata")?;
                b.end()?;
                seen.metadata
                    .push((r.offset, r.body.len() as u64 + 9, name.clone()));
                metadata.push((name, map));
            }
            op::ATTACHMENT => seen.attachments += 1,
            other => {
                return Err(format!(
                    "{} at byte {}: not a data-section record (corrupt)",
                    record_name(other),
                    r.offset
                )
                .into())
            }
        }
    }
    if first {
        return Err("data section: no Header record (corrupt)"
            .to_string()
            .into());
    }
    if let Some(o) = owed.take() {
        chunk_done(o, &mut seen, &mut indexes)?;
    }
    cross_check(summary, &seen)?;
    Ok(metadata)
}

fn channel_of(r: &Record) -> Result<u16, String> {
    Body::new(r.body, r.offset, r.opcode).u16("channel id")
}

/// Counts a message against the declarations seen so far.
#[inline]
fn note_message(seen: &mut Seen, m: &Message, offset: u64) -> Result<(), String> {
    count_message(seen, m, offset)?;
    seen.bounds = Some(widen(seen.bounds, m.log_time, m.log_time));
    Ok(())
}

/// [`note_message`] without the file's time bounds (a chunk's messages
/// widen them once, by the chunk's bounds).
#[inline]
fn count_message(seen: &mut Seen, m: &Message, offset: u64) -> Result<(), String> {
    let Some(Some(count)) = seen.message_counts.get_mut(usize::from(m.channel_id)) else {
        return Err(undefined_channel(m, offset));
    };
    *count += 1;
    Ok(())
}

/// The channel `id` is defined (its messages are counted).
fn defined(seen: &Seen, id: u16) -> bool {
    matches!(seen.message_counts.get(usize::from(id)), Some(Some(_)))
}

#[cold]
#[inline(never)]
fn undefined_channel(m: &Message, offset: u64) -> String {
    format!(
        "Message at byte {offset}: channel id {} is not defined before it (corrupt)",
        m.channel_id
    )
}

/// Time bounds widened to take `lo..=hi`.
#[inline]
fn widen(bounds: Option<(u64, u64)>, lo: u64, hi: u64) -> (u64, u64) {
    match bounds {
        None => (lo, hi),
        Some((a, b)) => (a.min(lo), b.max(hi)),
    }
}

/// What the chunks of a file share, one after the other: one zstd
/// context, one buffer decompressed into, and the message index entries'
/// lists checked, to be filled again for the next chunk (a chunk's lists
/// grown afresh were reallocations and new pages on every chunk).
#[derive(Default)]
struct ChunkScratch {
    zstd: Option<zstd::bulk::Decompressor<'static>>,
    buf: Vec<u8>,
    spent: Vec<Vec<(u64, u64)>>,
    /// Per channel id, 1 + its place in the chunk's message index lists
    /// being made, or 0 (every entry 0 between chunks): a message's list
    /// found by one look-up, not a scan of the chunk's channels (an array
    /// of every id, so a `u16` index needs no bounds check).
    slot_of: Option<Box<[u32; 1 << 16]>>,
    /// The chunks decompressed ahead, when a thread does that
    /// ([`inflate_ahead`]).
    ahead: Option<Ahead>,
}

/// What [`read_chunk`] gives: the chunk's index as read, the message
/// index entries it owes and bytes of the data section already hashed
/// (their address and length) with their CRC, for the data section's:
/// an uncompressed chunk's records, or a compressed chunk's whole record
/// when [`inflate_ahead`] hashed it.
type ChunkRead = (
    ChunkIndex,
    BTreeMap<u16, Vec<(u64, u64)>>,
    Option<(usize, usize, crc32fast::Hasher)>,
);

/// A chunk record's fields.
struct ChunkHeader<'a> {
    start: u64,
    end: u64,
    /// uncompressed size
    size: u64,
    crc: u32,
    compression: String,
    /// the records as stored
    packed: &'a [u8],
}

fn chunk_header<'a>(r: &Record<'a>) -> Result<ChunkHeader<'a>, String> {
    let mut b = Body::new(r.body, r.offset, r.opcode);
    let start = b.u64("message start time")?;
    let end = b.u64("message end time")?;
    let size = b.u64("uncompressed size")?;
    let crc = b.u32("uncompressed CRC")?;
    let compression = b.string("compression")?;
    let len = b.u64("records length")?;
    let packed = b.take(len, "records")?;
    b.end()?;
    Ok(ChunkHeader {
        start,
        end,
        size,
        crc,
        compression,
        packed,
    })
}

/// Decompresses the records of the chunk at byte `at` (`compression`
/// "zstd" or "lz4") into `buf`, which must then hold exactly `size` bytes
/// (`size` at most [`MAX_CHUNK_BYTES`]; nothing past it is ever written).
fn inflate(
    compression: &str,
    packed: &[u8],
    size: u64,
    at: u64,
    zstd: &mut Option<zstd::bulk::Decompressor<'static>>,
    buf: &mut Vec<u8>,
) -> Result<(), String> {
    let n = if compression == "lz4" {
        // the frame's blocks decoded straight into the reused buffer: it
        // keeps its bytes from the chunk before (zeroed only as it grows),
        // and the declared size bounds every block, whatever the frame claims
        if buf.len() < size as usize {
            buf.resize(size as usize, 0);
        }
        buf.truncate(size as usize);
        inflate_lz4(packed, buf).map_err(|e| {
            format!(
                "Chunk at byte {at}: lz4 data does not decompress to its declared {size} bytes: {e} (corrupt)"
            )
        })?
    } else {
        buf.clear();
        buf.reserve(size as usize);
        let z = match zstd {
            Some(z) => z,
            None => zstd.insert(
                zstd::bulk::Decompressor::new()
                    .map_err(|e| format!("Chunk at byte {at}: cannot start zstd: {e}"))?,
            ),
        };
        z.decompress_to_buffer(packed, buf).map_err(|e| {
            format!(
                "Chunk at byte {at}: zstd data does not decompress to its declared {size} bytes: {e} (corrupt)"
            )
        })?
    };
    if n as u64 != size {
        let n = if n as u64 > size {
            format!("more than {size}")
        } else {
            n.to_string()
        };
        return Err(format!(
            "Chunk at byte {at}: decompresses to {n} bytes, its header says {size} (corrupt)"
        ));
    }
    Ok(())
}

/// The LZ4 frame format's magic number (LZ4 Frame Format Description,
/// section "General structure of LZ4 Frame format").
const LZ4_MAGIC: u32 = 0x184D_2204;
/// The magic numbers of skippable frames, which a decoder passes over.
const LZ4_SKIPPABLE: std::ops::RangeInclusive<u32> = 0x184D_2A50..=0x184D_2A5F;
/// How far back an LZ4 match reaches: the dictionary of a linked block.
const LZ4_WINDOW: usize = 64 * 1024;

/// The compressed bytes of an LZ4 frame, read front to back.
struct Lz4In<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Lz4In<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], String> {
        if n > self.bytes.len() - self.pos {
            return Err(format!(
                "the data ends inside the {what} at byte {} of the records ({n} bytes wanted, {} left)",
                self.pos,
                self.bytes.len() - self.pos
            ));
        }
        let s = &self.bytes[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn u8(&mut self, what: &str) -> Result<u8, String> {
        Ok(self.take(1, what)?[0])
    }

    fn u32(&mut self, what: &str) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.take(4, what)?.try_into().unwrap()))
    }

    fn u64(&mut self, what: &str) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.take(8, what)?.try_into().unwrap()))
    }
}

/// Decodes the LZ4 frames in `packed` (one, as the mcap CLI, ros2 bag and
/// our writer make it; concatenated and skippable frames as the format
/// allows) block by block straight into `out`, and returns how many bytes
/// they hold, or `out.len() + 1` when they would hold more. A linked block takes the 64 KiB decoded before it as its
/// dictionary; block and content checksums are verified where the frame
/// has them; nothing is written past `out`; anything not as the format
/// says is an error.
fn inflate_lz4(packed: &[u8], out: &mut [u8]) -> Result<usize, String> {
    let size = out.len();
    let mut p = Lz4In {
        bytes: packed,
        pos: 0,
    };
    let mut n = 0usize;
    while p.pos < packed.len() {
        let frame_at = p.pos;
        let magic = p.u32("frame magic")?;
        if LZ4_SKIPPABLE.contains(&magic) {
            let len = p.u32("skippable frame's size")?;
            p.take(len as usize, "skippable frame")?;
            continue;
        }
        if magic != LZ4_MAGIC {
            return Err(format!(
                "the frame at byte {frame_at} of the records starts {magic:#010x}, not an LZ4 frame's magic {LZ4_MAGIC:#010x}"
            ));
        }
        let descriptor = p.pos;
        let flg = p.u8("frame descriptor")?;
        let bd = p.u8("frame descriptor")?;
        if flg >> 6 != 1 {
            return Err(format!(
                "the frame at byte {frame_at} of the records has version {}, not 1",
                flg >> 6
            ));
        }
        if flg & 0x02 != 0 || bd & 0x8F != 0 {
            return Err(format!(
                "the frame at byte {frame_at} of the records sets reserved descriptor bits (FLG {flg:#04x}, BD {bd:#04x})"
            ));
        }
        if flg & 0x01 != 0 {
            return Err(format!(
                "the frame at byte {frame_at} of the records needs a dictionary (Dict-ID set), which an MCAP chunk cannot supply"
            ));
        }
        let independent = flg & 0x20 != 0;
        let block_sums = flg & 0x10 != 0;
        let content_sum = flg & 0x04 != 0;
        let max_block = match (bd >> 4) & 7 {
            4 => 64 << 10,
            5 => 256 << 10,
            6 => 1 << 20,
            7 => 4 << 20,
            c => {
                return Err(format!(
                    "the frame at byte {frame_at} of the records has block maximum size code {c}, not 4-7"
                ))
            }
        };
        let content_size = if flg & 0x08 != 0 {
            Some(p.u64("frame content size")?)
        } else {
            None
        };
        let hc = p.u8("frame header checksum")?;
        let want = (xxhash_rust::xxh32::xxh32(&packed[descriptor..p.pos - 1], 0) >> 8) as u8;
        if hc != want {
            return Err(format!(
                "the frame at byte {frame_at} of the records has header checksum {hc:#04x}, its descriptor's is {want:#04x}"
            ));
        }
        let start = n;
        if let Some(c) = content_size {
            if c > (size - start) as u64 {
                return Err(format!(
                    "the frame at byte {frame_at} of the records declares {c} bytes of content, more than the {} left",
                    size - start
                ));
            }
        }
        let mut hasher = content_sum.then(|| xxhash_rust::xxh32::Xxh32::new(0));
        loop {
            let block_at = p.pos;
            let word = p.u32("block size")?;
            if word == 0 {
                break;
            }
            let stored = word & 0x8000_0000 != 0;
            let len = (word & 0x7FFF_FFFF) as usize;
            if len > max_block {
                return Err(format!(
                    "the block at byte {block_at} of the records holds {len} bytes, over the frame's {max_block}-byte blocks"
                ));
            }
            let data = p.take(len, "block")?;
            if block_sums {
                let sum = p.u32("block checksum")?;
                let got = xxhash_rust::xxh32::xxh32(data, 0);
                if got != sum {
                    return Err(format!(
                        "the block at byte {block_at} of the records has checksum {sum:#010x}, its bytes' is {got:#010x}"
                    ));
                }
            }
            let (before, rest) = out.split_at_mut(n);
            let left = rest.len();
            let room = left.min(max_block);
            let dst = &mut rest[..room];
            let m = if stored {
                // `len` is within the block size: only the chunk can be short
                let Some(dst) = dst.get_mut(..len) else {
                    return Ok(size + 1);
                };
                dst.copy_from_slice(data);
                len
            } else {
                let decoded = if independent || n == start {
                    lz4_flex::block::decompress_into(data, dst)
                } else {
                    let dict = &before[start.max(n - LZ4_WINDOW.min(n))..];
                    lz4_flex::block::decompress_into_with_dict(data, dst, dict)
                };
                match decoded {
                    Ok(m) => m,
                    Err(lz4_flex::block::DecompressError::OutputTooSmall { .. })
                        if room == left =>
                    {
                        return Ok(size + 1)
                    }
                    Err(lz4_flex::block::DecompressError::OutputTooSmall { .. }) => {
                        return Err(format!(
                            "the block at byte {block_at} of the records decodes to more than the frame's {max_block}-byte blocks"
                        ))
                    }
                    Err(e) => return Err(format!("the block at byte {block_at} of the records: {e}")),
                }
            };
            if let Some(h) = hasher.as_mut() {
                h.update(&dst[..m]);
            }
            n += m;
        }
        if let Some(c) = content_size {
            if (n - start) as u64 != c {
                return Err(format!(
                    "the frame at byte {frame_at} of the records declares {c} bytes of content and holds {}",
                    n - start
                ));
            }
        }
        if let Some(h) = hasher {
            let sum = p.u32("content checksum")?;
            let got = h.digest();
            if got != sum {
                return Err(format!(
                    "the frame at byte {frame_at} of the records has content checksum {sum:#010x}, its content's is {got:#010x}"
                ));
            }
        }
    }
    Ok(n)
}

/// A chunk's records decompressed ahead of the walk ([`inflate_ahead`]):
/// the chunk record's offset, its records, and the CRC of the record as
/// stored (its opcode to its last byte), for the data section's.
struct Inflated {
    at: u64,
    records: Vec<u8>,
    stored: crc32fast::Hasher,
}

/// How many chunk buffers [`inflate_ahead`] makes of its own: with the
/// walk's own buffer that is two, one chunk decompressed while the walk
/// reads the one before, handed over when the walk asks for it (a
/// rendezvous) and the walk's spent buffer waited for. A chunk sent ahead
/// on a channel of one, and a new buffer made whenever the spent one had
/// not come back yet, had four chunk buffers alive at a 4 h drive's peak
/// (33.6 MB of its 39.2 MB of heap) and more the longer the drive.
const INFLATE_AHEAD: usize = 1;

/// Decompresses the compressed chunks of the data section `data` (up to
/// DataEnd at `data_end_at`) in file order, on a thread of its own, while
/// the walk reads the chunks before them: each chunk's records are sent
/// on `tx`, and the buffers come back on `spent`. It only ever does what
/// the walk would: the same size limits, per chunk and in all, and it
/// stops at the first thing that is not as it should be (a record that
/// does not parse, a chunk over a limit or that does not decompress to
/// its size), leaving the walk to decompress that chunk itself and give
/// its error. It stops too when the walk no longer takes its chunks.
fn inflate_ahead(
    data: &[u8],
    data_end_at: usize,
    budget: u64,
    tx: std::sync::mpsc::SyncSender<Inflated>,
    spent: std::sync::mpsc::Receiver<Vec<u8>>,
    release: &Release<'_>,
) {
    let mut recs = Records::new(&data[8..data_end_at], 8, "data section");
    let mut zstd = None;
    let mut inflated = 0u64;
    let mut made = 0;
    while let Ok(Some(r)) = recs.next_record() {
        if r.opcode != op::CHUNK {
            continue;
        }
        let Ok(h) = chunk_header(&r) else { return };
        if h.compression.is_empty() {
            continue;
        }
        inflated += h.size;
        if h.size > MAX_CHUNK_BYTES || inflated > budget {
            return;
        }
        let mut buf = match spent.try_recv() {
            Ok(b) => b,
            Err(_) if made < INFLATE_AHEAD => {
                made += 1;
                Vec::new()
            }
            Err(_) => match spent.recv() {
                Ok(b) => b,
                Err(_) => return,
            },
        };
        if inflate(
            &h.compression,
            h.packed,
            h.size,
            r.offset,
            &mut zstd,
            &mut buf,
        )
        .is_err()
        {
            return;
        }
        // the record hashed for the data section's CRC while its bytes
        // are at hand, and given back: the walk reads no more of it than
        // its header (its resident pages were the reader's ahead and behind)
        let from = r.offset as usize;
        let to = from + 9 + r.body.len();
        let mut stored = crc32fast::Hasher::new();
        stored.update(&data[from..to]);
        release(from, to);
        let chunk = Inflated {
            at: r.offset,
            records: buf,
            stored,
        };
        if tx.send(chunk).is_err() {
            return;
        }
    }
}

/// The walk's end of [`inflate_ahead`].
struct Ahead {
    rx: std::sync::mpsc::Receiver<Inflated>,
    back: std::sync::mpsc::Sender<Vec<u8>>,
    /// A chunk received for a later record than the one asked for.
    pending: Option<Inflated>,
}

impl Ahead {
    /// The records of the chunk at byte `at`, when they were decompressed
    /// ahead (else the walk decompresses them itself).
    fn take(&mut self, at: u64) -> Option<Inflated> {
        loop {
            let next = match self.pending.take() {
                Some(p) => p,
                None => self.rx.recv().ok()?,
            };
            if next.at == at {
                return Some(next);
            }
            if next.at > at {
                self.pending = Some(next);
                return None;
            }
            let _ = self.back.send(next.records);
        }
    }
}

/// Decompresses, verifies and walks one chunk; returns its index as read,
/// the message index entries it owes and its records' CRC when it is
/// uncompressed ([`ChunkRead`]).
#[allow(clippy::type_complexity)]
fn read_chunk<E>(
    r: &Record,
    seen: &mut Seen,
    scratch: &mut ChunkScratch,
    inflated: &mut u64,
    budget: u64,
    on_message: &mut impl FnMut(Message) -> Result<(), E>,
) -> Result<ChunkRead, ReadError<E>> {
    let ChunkScratch {
        zstd,
        buf,
        spent,
        slot_of,
        ahead,
    } = scratch;
    let slot_of = slot_of.get_or_insert_with(|| {
        vec![0u32; 1 << 16]
            .into_boxed_slice()
            .try_into()
            .expect("1 << 16 entries")
    });
    let ChunkHeader {
        start,
        end,
        size,
        crc,
        compression,
        packed,
    } = chunk_header(r)?;
    let len = packed.len() as u64;
    let at = r.offset;

    if size > MAX_CHUNK_BYTES {
        return Err(format!(
            "Chunk at byte {at}: uncompressed size {size} bytes is over the {MAX_CHUNK_BYTES}-byte limit (corrupt, or rewrite with smaller chunks)"
        )
        .into());
    }
    *inflated += size;
    if *inflated > budget {
        return Err(format!(
            "Chunk at byte {at}: the chunks claim {inflated} bytes uncompressed, over {budget} bytes ({MAX_EXPANSION}× the file's size, at least {MIN_BUDGET}) (corrupt)"
        )
        .into());
    }
    if crc == 0 {
        return Err(format!(
            "Chunk at byte {at}: CRC is 0 (not computed): drivebench only reads files whose every CRC can be checked"
        )
        .into());
    }
    let compression_is_none = compression.is_empty();
    // the CRC of the record as stored, when inflate_ahead computed it
    let mut record_crc = None;
    let records: &[u8] = match compression.as_str() {
        "" => {
            if len != size {
                return Err(format!(
                    "Chunk at byte {at}: uncompressed chunk holds {len} bytes, its header says {size} (corrupt)"
                )
                .into());
            }
            packed
        }
        "zstd" | "lz4" => {
            let early = ahead.as_mut().and_then(|a| a.take(at));
            if let Some(Inflated {
                records, stored, ..
            }) = early
            {
                let spent = std::mem::replace(buf, records);
                if let Some(a) = ahead.as_ref() {
                    let _ = a.back.send(spent);
                }
                record_crc = Some(stored);
            } else {
                inflate(&compression, packed, size, at, zstd, buf)?;
            }
            buf
        }
        other => {
            return Err(
                format!("Chunk at byte {at}: unknown compression `{other}` (corrupt)").into(),
            )
        }
    };
    // The records are hashed a piece at a time just ahead of the walk, so
    // each byte is read while it is in cache (hashed whole first, a chunk
    // was read through twice, from memory each time). The walk's messages
    // are handed on before the CRC is known; when it does not match, that
    // is the error whatever the walk found, as when it was checked first.
    let mut hasher = crc32fast::Hasher::new();
    let mut hashed = 0usize;
    // a chunk holds a few channels: found by a scan, not a map lookup
    let mut per_channel: Vec<(u16, Vec<(u64, u64)>)> = Vec::new();
    let mut inner = Records::new(records, 0, "chunk");
    // gives the messages' time bounds, empty while `lo > hi` (a min and a
    // max per message in registers, not an Option widened in memory)
    let walked = (|| -> Result<(u64, u64), ReadError<E>> {
        let (mut lo, mut hi) = (u64::MAX, u64::MIN);
        loop {
            let m = match inner.next_whole() {
                Some(m) => m,
                None => match inner
                    .next_record_slow()
                    .map_err(|e| format!("Chunk at byte {at}: {e}"))?
                {
                    Some(m) => m,
                    None => break,
                },
            };
            if inner.pos > hashed {
                let to = records.len().min(inner.pos.max(hashed + CHUNK_CRC_PIECE));
                hasher.update(&records[hashed..to]);
                hashed = to;
            }
            let inside =
                |e: String| format!("Chunk at byte {at}: {e} (offset {} in the chunk)", m.offset);
            match m.opcode {
                op::SCHEMA => seen.schema(parse_schema(&m).map_err(inside)?, at)?,
                op::CHANNEL => seen.channel(parse_channel(&m).map_err(inside)?, at)?,
                op::MESSAGE => {
                    let msg = parse_message(&m).map_err(inside)?;
                    let id = usize::from(msg.channel_id);
                    // a channel's messages are counted by its list's length
                    // after the chunk: whether it is defined is asked at its
                    // first message in the chunk (a channel is never
                    // undefined again), with the error `count_message` gives
                    let slot = match slot_of[id] {
                        0 => {
                            if !defined(seen, msg.channel_id) {
                                return Err(undefined_channel(&msg, at).into());
                            }
                            per_channel.push((msg.channel_id, spent.pop().unwrap_or_default()));
                            slot_of[id] = per_channel.len() as u32;
                            per_channel.len() - 1
                        }
                        s => s as usize - 1,
                    };
                    per_channel[slot].1.push((msg.log_time, m.offset));
                    lo = lo.min(msg.log_time);
                    hi = hi.max(msg.log_time);
                    on_message(msg).map_err(ReadError::Caller)?;
                }
                other => {
                    return Err(format!(
                        "Chunk at byte {at}: {} at offset {} does not belong in a chunk (corrupt)",
                        record_name(other),
                        m.offset
                    )
                    .into())
                }
            }
        }
        Ok((lo, hi))
    })();
    for (c, listed) in &per_channel {
        slot_of[usize::from(*c)] = 0;
        if let Some(Some(count)) = seen.message_counts.get_mut(usize::from(*c)) {
            *count += listed.len() as u64;
        }
    }
    hasher.update(&records[hashed..]);
    let computed = hasher.clone().finalize();
    if computed != crc {
        return Err(format!(
            "Chunk at byte {at}: CRC mismatch (stored 0x{crc:08x}, computed 0x{computed:08x} over its {size} uncompressed bytes): the chunk is corrupt"
        )
        .into());
    }
    let (lo, hi) = walked?;
    let bounds = (lo <= hi).then_some((lo, hi));
    if let Some((lo, hi)) = bounds {
        seen.bounds = Some(widen(seen.bounds, lo, hi));
    }
    let (t0, t1) = bounds.unwrap_or((0, 0));
    if (t0, t1) != (start, end) {
        return Err(format!(
            "Chunk at byte {at}: header says messages from {start} to {end} ns, they run from {t0} to {t1} (corrupt)"
        )
        .into());
    }
    let index = ChunkIndex {
        start,
        end,
        chunk_start_offset: at,
        chunk_length: r.body.len() as u64 + 9,
        message_index_offsets: BTreeMap::new(),
        message_index_length: 0,
        compression,
        compressed_size: len,
        uncompressed_size: size,
    };
    let hashed = match record_crc {
        Some(h) => Some((r.body.as_ptr() as usize - 9, r.body.len() + 9, h)),
        None => compression_is_none.then_some((records.as_ptr() as usize, records.len(), hasher)),
    };
    Ok((index, per_channel.into_iter().collect(), hashed))
}

/// A message index must list exactly the messages its chunk holds on its
/// channel, in order.
fn check_message_index(
    r: &Record,
    chunk_at: u64,
    owed: &mut BTreeMap<u16, Vec<(u64, u64)>>,
    spent: &mut Vec<Vec<(u64, u64)>>,
) -> Result<(), String> {
    let mut b = Body::new(r.body, r.offset, r.opcode);
    let channel = b.u16("channel id")?;
    let entries = b.bytes32("records")?;
    b.end()?;
    let mut expected = owed.remove(&channel).unwrap_or_default();
    // compared in place, entry by entry (no list built per index)
    let entry = |e: &[u8]| {
        (
            u64::from_le_bytes(e[..8].try_into().expect("8")),
            u64::from_le_bytes(e[8..].try_into().expect("8")),
        )
    };
    let matches = !entries.is_empty()
        && entries.len() % 16 == 0
        && entries.len() / 16 == expected.len()
        && entries
            .chunks_exact(16)
            .zip(&expected)
            .all(|(e, &x)| entry(e) == x);
    let listed = expected.len();
    expected.clear();
    spent.push(expected);
    if !matches {
        return Err(format!(
            "MessageIndex at byte {}: its {} entries for channel {channel} do not match the times and offsets of that channel's {} messages in the chunk at byte {chunk_at} (corrupt)",
            r.offset,
            entries.len() / 16,
            listed
        ));
    }
    Ok(())
}

/// After a chunk's message indexes: either every channel of the chunk was
/// indexed, or none was (a writer may omit message indexes). `owed` holds
/// the channels whose index did not follow, `indexed` how many did.
fn check_indexes_complete(owed: &OwedIndexes) -> Result<(), String> {
    match owed.channels.keys().next() {
        Some(id) if owed.indexed > 0 => Err(format!(
            "Chunk at byte {}: channel {id} has messages in it but no MessageIndex after it, while other channels have one (corrupt)",
            owed.chunk_at
        )),
        _ => Ok(()),
    }
}

/// The message index entries a chunk owes: channel → [(time, offset)].
struct OwedIndexes {
    chunk_at: u64,
    channels: BTreeMap<u16, Vec<(u64, u64)>>,
    indexed: usize,
    /// The chunk's index as read, its message indexes added as they come.
    index: ChunkIndex,
}

/// A chunk and the message indexes after it read: they must be complete,
/// and the chunk is compared with its index in the summary.
fn chunk_done(o: OwedIndexes, seen: &mut Seen, indexes: &mut ChunkIndexes) -> Result<(), String> {
    check_indexes_complete(&o)?;
    seen.chunk(o.index, indexes)
}

/// The summary must describe the data section exactly.
fn cross_check(s: &Summary, seen: &Seen) -> Result<(), String> {
    for (id, sch) in &s.decl.schemas {
        if seen.schemas.get(id) != Some(sch) {
            return Err(format!(
                "summary section: schema {id} (`{}`) differs from the data section's (corrupt)",
                sch.name
            ));
        }
    }
    for (id, c) in &s.decl.channels {
        if seen.channels.get(id) != Some(c) {
            return Err(format!(
                "summary section: channel {id} ({}) differs from the data section's (corrupt)",
                c.topic
            ));
        }
    }
    if let Some(id) = seen
        .channels
        .keys()
        .find(|id| !s.decl.channels.contains_key(id))
    {
        return Err(format!(
            "summary section: channel {id} of the data section is missing from the summary (corrupt)"
        ));
    }
    if let Some((at, st)) = &s.statistics {
        let counts: BTreeMap<u16, u64> = seen
            .message_counts
            .iter()
            .enumerate()
            .filter_map(|(k, n)| n.filter(|&n| n > 0).map(|n| (k as u16, n)))
            .collect();
        let (t0, t1) = seen.bounds.unwrap_or((0, 0));
        let expected = Statistics {
            message_count: counts.values().sum(),
            schema_count: u16::try_from(seen.schemas.len()).unwrap_or(u16::MAX),
            channel_count: seen.channels.len() as u32,
            attachment_count: seen.attachments as u32,
            metadata_count: seen.metadata.len() as u32,
            chunk_count: seen.chunks as u32,
            message_start_time: t0,
            message_end_time: t1,
            channel_message_counts: counts,
        };
        if *st != expected {
            return Err(format!(
                "Statistics at byte {at}: the counts or times ({} messages, {} chunks, {}..{} ns) differ from the data section ({} messages, {} chunks, {}..{} ns) (corrupt)",
                st.message_count,
                st.chunk_count,
                st.message_start_time,
                st.message_end_time,
                expected.message_count,
                expected.chunk_count,
                t0,
                t1
            ));
        }
    }
    if s.chunk_indexes as u64 != seen.chunks {
        return Err(format!(
            "summary section: {} chunk indexes for {} chunks (corrupt)",
            s.chunk_indexes, seen.chunks
        ));
    }
    if let Some((at, chunk)) = seen.chunk_mismatch {
        return Err(format!(
            "ChunkIndex at byte {at}: does not describe the chunk at byte {chunk} (offsets, sizes, times or message indexes differ) (corrupt)"
        ));
    }
    if s.metadata_indexes.len() != seen.metadata.len() {
        return Err(format!(
            "summary section: {} metadata indexes for {} metadata records (corrupt)",
            s.metadata_indexes.len(),
            seen.metadata.len()
        ));
    }
    for ((at, offset, length, name), (o, l, n)) in s.metadata_indexes.iter().zip(&seen.metadata) {
        if (offset, length, name) != (o, l, n) {
            return Err(format!(
                "MetadataIndex at byte {at}: points at byte {offset} ({length} bytes, `{name}`), the metadata record is at byte {o} ({l} bytes, `{n}`) (corrupt)"
            ));
        }
    }
    if s.attachment_indexes != seen.attachments {
        return Err(format!(
            "summary section: {} attachment indexes for {} attachments (corrupt)",
            s.attachment_indexes, seen.attachments
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use lz4_flex::frame::{BlockMode, BlockSize, FrameEncoder, FrameInfo};
    use std::io::Write;

    /// Bytes that compress, with matches reaching back across 64 KiB
    /// blocks (so linked blocks use their dictionary).
    fn content(len: usize) -> Vec<u8> {
        let mut x = 0x9E37_79B9u32;
        let words: Vec<Vec<u8>> = (0..40)
            .map(|i| format!("{{\"t\":{i},\"v\":{}}}", i * 37).into_bytes())
            .collect();
        let mut out = Vec::with_capacity(len + 64);
        while out.len() < len {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            out.extend_from_slice(&words[(x % 40) as usize]);
            out.push((x >> 24) as u8);
        }
        out.truncate(len);
        out
    }

    fn frame(info: FrameInfo, data: &[u8]) -> Vec<u8> {
        let mut e = FrameEncoder::with_frame_info(info, Vec::new());
        e.write_all(data).unwrap();
        e.finish().unwrap()
    }

    fn decode(packed: &[u8], size: usize) -> Result<Vec<u8>, String> {
        let mut buf = Vec::new();
        inflate("lz4", packed, size as u64, 1234, &mut None, &mut buf)?;
        Ok(buf)
    }

    #[test]
    fn lz4_frames_of_every_kind_decode_to_their_content() {
        for len in [0usize, 1, 100, 65_536, 200_000, 1_100_000] {
            let data = content(len);
            for mode in [BlockMode::Independent, BlockMode::Linked] {
                for bs in [BlockSize::Max64KB, BlockSize::Max256KB, BlockSize::Max4MB] {
                    for sums in [false, true] {
                        for with_size in [false, true] {
                            let info = FrameInfo::new()
                                .block_mode(mode)
                                .block_size(bs)
                                .block_checksums(sums)
                                .content_checksum(sums)
                                .content_size(with_size.then_some(len as u64));
                            let packed = frame(info, &data);
                            let got = decode(&packed, len).unwrap_or_else(|e| {
                                panic!("{len} {mode:?} {bs:?} {sums} {with_size}: {e}")
                            });
                            assert!(got == data, "{len} {mode:?} {bs:?} {sums} {with_size}");
                        }
                    }
                }
            }
        }
        // our writer's frames, and two frames back to back with a
        // skippable frame between them
        let data = content(300_000);
        let ours = frame(FrameInfo::new(), &data);
        assert!(decode(&ours, data.len()).unwrap() == data);
        let mut two = frame(FrameInfo::new(), &data[..100_000]);
        two.extend_from_slice(&0x184D_2A53u32.to_le_bytes());
        two.extend_from_slice(&3u32.to_le_bytes());
        two.extend_from_slice(b"abc");
        two.extend(frame(
            FrameInfo::new().block_mode(BlockMode::Linked),
            &data[100_000..],
        ));
        assert!(decode(&two, data.len()).unwrap() == data);
        // the reused buffer is longer than the next chunk
        let mut buf = content(500_000);
        inflate("lz4", &ours, data.len() as u64, 0, &mut None, &mut buf).unwrap();
        assert!(buf == data);
    }

    #[test]
    fn lz4_frames_not_as_the_format_says_are_errors() {
        let data = content(200_000);
        let info = FrameInfo::new()
            .block_mode(BlockMode::Linked)
            .block_size(BlockSize::Max64KB)
            .block_checksums(true)
            .content_checksum(true)
            .content_size(Some(data.len() as u64));
        let good = frame(info, &data);
        let n = data.len();
        assert!(decode(&good, n).unwrap() == data);
        let err = |b: &[u8], size: usize, what: &str| {
            let e = decode(b, size).expect_err(what);
            assert!(
                e.starts_with("Chunk at byte 1234: ") && e.ends_with("(corrupt)"),
                "{what}: {e}"
            );
            e
        };
        // a wrong magic, version, reserved bit, block size code, header checksum
        for (i, x, what) in [
            (0, 1, "magic"),
            (4, 0x80, "version"),
            (4, 0x02, "reserved"),
            (5, 0x40, "block size"),
            (14, 1, "header checksum"),
        ] {
            let mut b = good.clone();
            b[i] ^= x;
            err(&b, n, what);
        }
        // a content checksum and a block checksum wrong, and a block's data
        let mut b = good.clone();
        let last = b.len() - 1;
        b[last] ^= 1;
        assert!(err(&b, n, "content sum").contains("content checksum"));
        let mut b = good.clone();
        b[19 + 4] ^= 1;
        assert!(err(&b, n, "block data").contains("checksum"));
        // truncated anywhere
        for cut in [0, 3, 6, 14, 15, 20, 1000, good.len() - 5, good.len() - 1] {
            if cut == 0 {
                assert!(decode(&good[..0], n).is_err());
            } else {
                err(&good[..cut], n, &format!("cut {cut}"));
            }
        }
        // content declared larger than the chunk, or frames that decode past it
        let e = err(&good, n - 1, "content size over");
        assert!(e.contains("declares"), "{e}");
        let plain = frame(FrameInfo::new().block_size(BlockSize::Max64KB), &data);
        let e = err(&plain, n - 1, "decodes past");
        assert!(
            e.contains(&format!("decompresses to more than {}", n - 1)),
            "{e}"
        );
        // a chunk that claims more than its frame holds
        let e = err(&plain, n + 1, "short");
        assert!(e.contains(&format!("decompresses to {n} bytes")), "{e}");
        // a block size over the frame's maximum; a stored block over the room
        let mut b = plain.clone();
        b[7..11].copy_from_slice(&(70_000u32).to_le_bytes());
        assert!(err(&b, n, "oversize").contains("over the frame's"));
        let mut stored = good[..15].to_vec();
        stored[4] &= !0x1C; // no checksums, no content size
        stored.truncate(6);
        stored.push((xxhash_rust::xxh32::xxh32(&stored[4..6], 0) >> 8) as u8);
        stored.extend_from_slice(&(0x8000_0000u32 | 5).to_le_bytes());
        stored.extend_from_slice(b"hello");
        stored.extend_from_slice(&0u32.to_le_bytes());
        assert!(decode(&stored, 5).unwrap() == b"hello");
        assert!(err(&stored, 4, "stored over").contains("decompresses to more than 4"));
        // a dictionary the chunk cannot supply
        let mut b = stored.clone();
        b[4] |= 0x01;
        err(&b, 5, "dict id");
    }

    #[test]
    fn lz4_frames_damaged_anywhere_never_panic() {
        let data = content(70_000);
        for info in [
            FrameInfo::new()
                .block_mode(BlockMode::Linked)
                .block_size(BlockSize::Max64KB),
            FrameInfo::new()
                .block_size(BlockSize::Max64KB)
                .content_size(Some(70_000)),
        ] {
            let good = frame(info, &data);
            let head = if good[4] & 0x08 != 0 { 15 } else { 7 };
            let at: Vec<usize> = (0..40)
                .chain((40..good.len()).step_by(101))
                .chain(good.len() - 16..good.len())
                .collect();
            for &i in &at {
                for x in [0x01u8, 0x80] {
                    let mut b = good.clone();
                    b[i] ^= x;
                    if i < head - 1 {
                        // the header checksum made right, to reach past it
                        b[head - 1] = (xxhash_rust::xxh32::xxh32(&b[4..head - 1], 0) >> 8) as u8;
                    }
                    for size in [data.len(), data.len() - 1] {
                        let _ = decode(&b, size);
                    }
                }
                let _ = decode(&good[..i], data.len());
            }
        }
    }
}
