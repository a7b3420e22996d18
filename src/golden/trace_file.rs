//! The golden trace file (`.dbtrace`): every state of every tick as raw
//! integers, columnar, each column delta-encoded and zstd-compressed, with a
//! checksum over the whole file so a truncated or corrupted file is reported
//! as such and never trusted.
//!
//! Layout (little endian):
//!
//! ```text
//! "DBTRACE1"                     magic, 8 bytes
//! u32 header length, header      JSON: TraceHeader
//! per field: u32 length, bytes   zstd(delta-encoded i32 column)
//! u64                            checksum of everything before it
//! ```
//!
//! The checksum and the header's `trace_hash` are XXH3-64 from schema 4 on
//! (`crate::fnv`: a hash designed for word-parallel input, the slowest
//! part of a read before), FNV-1a 64 in files of schema 1–3, which still
//! read and gate ([`HashKind::of_schema`]).
//!
//! The header's `schema` is [`TRACE_SCHEMA`]; files written before it had
//! none (schema 1: no `schema`, no `recording_hash`) still decode, so that
//! `check` can say which fields are stale and `bless` can rewrite them.
//! Nothing the header claims is trusted for allocation: the frame count is
//! bounded by what the file's columns can hold ([`ZSTD_MAX_EXPANSION`]).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::firmware::frame::{Field, Format};
use crate::util::atomic_file::{write_atomic, write_atomic_with};

const MAGIC: &[u8; 8] = b"DBTRACE1";
/// zstd level: small files, fast enough to write the corpus in a second.
const ZSTD_LEVEL: i32 = 9;
/// zstd window: 128 KiB, so that a reader streaming every column of a
/// trace at once ([`GoldenBlocks`]) holds one small window per column
/// (a default level-9 window is 4 MiB: 600 MiB for the 150 columns of a
/// recording's four long traces). The values are delta-encoded sensor
/// states: what lies further back than this rarely repeats.
const ZSTD_WINDOW_LOG: u32 = 17;
/// Frames per zstd frame of a column: a column is its pieces' zstd frames
/// one after the other (any zstd reader reads them as one stream), so a
/// writer holds one piece of each column (64 KiB), not a whole column
/// (4 bytes a frame: 58 MB per column of a 4 h drive). Measured against
/// one frame per column: 1.6 % larger on `mixed_10min/kf5-rls`, 2.1 % on
/// `eudc_extra_urban/kf4` (65536 frames: 1.6 % and 0.8 %, for 4 times the
/// memory: `bless` of a 10 min drive peaked at 63 MB with them).
const PIECE_FRAMES: usize = 16384;
/// The header schema this drivebench writes: 2 added `schema` and
/// `recording_hash`, 3 added `made_from` (`provenance`: calibration entries,
/// code version, cost table hash), 4 made the trace hash and the file
/// checksum XXH3-64 (they were FNV-1a 64), 5 the recording hash
/// ([`HashKind::of_recording_hash`]).
pub const TRACE_SCHEMA: u32 = 5;
/// The oldest header schema `check` trusts: a schema-2 golden still gates
/// (its drift cannot be attributed: "blessed before drift attribution").
pub const OLDEST_TRUSTED_SCHEMA: u32 = 2;
/// The most bytes zstd can expand one compressed byte into: a block holds
/// at most 128 KiB (RFC 8878 §3.1.1.2.3) and an RLE block takes at least
/// 4 bytes (3 of header, 1 of content).
pub const ZSTD_MAX_EXPANSION: u64 = 128 * 1024 / 4;

fn schema_1() -> u32 {
    1
}

/// What a trace file says about itself.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TraceHeader {
    /// The header schema ([`TRACE_SCHEMA`]); 1 when absent.
    #[serde(default = "schema_1")]
    pub schema: u32,
    pub recording: String,
    /// The content hash of the recording file the trace was replayed from,
    /// hex (`session::recording_hash`; the hash of its `.origin.toml`):
    /// XXH3-64 of its bytes from schema 5 on, FNV-1a 64 in schemas 2–4
    /// ([`HashKind::of_recording_hash`]). Empty in schema 1.
    #[serde(default)]
    pub recording_hash: String,
    pub pipeline: String,
    pub frames: u64,
    pub fields: Vec<FieldHeader>,
    /// The hash of the raw row-major values (their little-endian bytes),
    /// hex: the trace's identity. XXH3-64 from schema 4 on, FNV-1a 64
    /// before ([`HashKind::of_schema`]).
    pub trace_hash: String,
    /// FNV-1a 64 of the calibration's raw integers, hex.
    pub calibration_hash: String,
    /// Events the replay counted (wrap, saturate, domain).
    pub events: u64,
    /// What the trace was made from besides the recording (schema 3):
    /// calibration entries, code version, cost table. Absent in schema 1–2.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub made_from: Option<super::provenance::MadeFrom>,
}

/// A field as the file records it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FieldHeader {
    pub name: String,
    /// `I14Q18`, `count` or `flag`.
    pub format: String,
    pub unit: String,
}

impl FieldHeader {
    pub fn of(f: &Field) -> FieldHeader {
        FieldHeader {
            name: f.name.to_string(),
            format: f.format_name(),
            unit: f.unit.to_string(),
        }
    }

    /// Fraction bits when the field is an IQ number.
    pub fn q(&self) -> Option<u32> {
        crate::q::QFormat::parse(&self.format).ok().map(|f| f.q())
    }
}

/// Fraction bits of a firmware field, when it is an IQ number.
pub fn field_q(f: &Field) -> Option<u32> {
    match f.format {
        Format::Q(q) => Some(q),
        Format::Count | Format::Flag => None,
    }
}

/// A trace as stored: header and row-major values.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoredTrace {
    pub header: TraceHeader,
    pub values: Vec<i32>,
}

/// A trace file that cannot be trusted or written.
#[derive(Debug, thiserror::Error)]
pub enum TraceFileError {
    #[error("{file}: cannot read: {source}")]
    Read {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: cannot write: {source}")]
    Write {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: golden trace is corrupt or truncated ({what}); regenerate it with `drivebench bless` after review")]
    Corrupt { file: PathBuf, what: String },
}

pub use crate::util::fnv::{fnv1a, xxh3, Fnv1a, Xxh3};

/// The hash function a trace file of a schema uses for its trace hash and
/// its checksum.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HashKind {
    /// FNV-1a 64: schemas 1–3.
    Fnv1a,
    /// XXH3-64: schema 4 on.
    Xxh3,
}

impl HashKind {
    pub fn of_schema(schema: u32) -> HashKind {
        if schema >= 4 {
            HashKind::Xxh3
        } else {
            HashKind::Fnv1a
        }
    }

    /// The hash of the header's `recording_hash` in a file of `schema`:
    /// XXH3-64 from schema 5 on, FNV-1a 64 before (byte-serial, it was 9 %
    /// of a `check`'s CPU on a 1 h log).
    pub fn of_recording_hash(schema: u32) -> HashKind {
        if schema >= 5 {
            HashKind::Xxh3
        } else {
            HashKind::Fnv1a
        }
    }

    /// A hash of this kind fed piece by piece.
    pub fn hasher(self) -> Hasher {
        match self {
            HashKind::Fnv1a => Hasher::Fnv1a(Fnv1a::new()),
            HashKind::Xxh3 => Hasher::Xxh3(Xxh3::new()),
        }
    }

    /// The checksum of a file's body.
    pub fn checksum(self, body: &[u8]) -> u64 {
        match self {
            HashKind::Fnv1a => fnv1a(body.iter().copied()),
            HashKind::Xxh3 => xxh3(body),
        }
    }

    /// The trace hash of row-major values.
    pub fn trace_hash(self, values: &[i32]) -> String {
        match self {
            HashKind::Fnv1a => {
                let mut h = Fnv1a::new();
                h.write_i32s(values);
                h.hex()
            }
            HashKind::Xxh3 => {
                let mut h = Xxh3::new();
                h.write_i32s(values);
                h.hex()
            }
        }
    }
}

/// A hash of either kind, fed piece by piece.
pub enum Hasher {
    Fnv1a(Fnv1a),
    Xxh3(Xxh3),
}

impl Hasher {
    pub fn write_bytes(&mut self, bytes: &[u8]) {
        match self {
            Hasher::Fnv1a(h) => h.write_bytes(bytes),
            Hasher::Xxh3(h) => h.write_bytes(bytes),
        }
    }

    pub fn write_i32s(&mut self, values: &[i32]) {
        match self {
            Hasher::Fnv1a(h) => h.write_i32s(values),
            Hasher::Xxh3(h) => h.write_i32s(values),
        }
    }

    pub fn value(&self) -> u64 {
        match self {
            Hasher::Fnv1a(h) => h.value(),
            Hasher::Xxh3(h) => h.value(),
        }
    }

    /// The value as 16 hex digits, as goldens store it.
    pub fn hex(&self) -> String {
        format!("{:016x}", self.value())
    }
}

/// The identity of a row-major trace, as this drivebench writes it
/// ([`TRACE_SCHEMA`]).
pub fn trace_hash(values: &[i32]) -> String {
    HashKind::of_schema(TRACE_SCHEMA).trace_hash(values)
}

/// The checksum kind a file's body and stored checksum agree on, if any:
/// XXH3 tried first (what is written), FNV for files of schema 1–3.
fn checksum_kind(body: &[u8], stored: u64) -> Option<HashKind> {
    [HashKind::Xxh3, HashKind::Fnv1a]
        .into_iter()
        .find(|k| k.checksum(body) == stored)
}

/// Encodes a trace file.
pub fn encode(header: &TraceHeader, values: &[i32]) -> Vec<u8> {
    let width = header.fields.len().max(1);
    let mut out = Vec::new();
    out.extend_from_slice(MAGIC);
    let json = serde_json::to_vec(header).expect("a header serialises");
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(&json);
    let mut zstd = compressor().expect("a zstd context");
    for j in 0..header.fields.len() {
        let column: Vec<i32> = values.iter().skip(j).step_by(width).copied().collect();
        let mut packed = Vec::new();
        let mut prev = 0i32;
        for piece in column.chunks(PIECE_FRAMES) {
            packed.extend_from_slice(&compress_piece(&mut zstd, piece, &mut prev));
        }
        out.extend_from_slice(&(packed.len() as u32).to_le_bytes());
        out.extend_from_slice(&packed);
    }
    let h = HashKind::of_schema(header.schema).checksum(&out);
    out.extend_from_slice(&h.to_le_bytes());
    out
}

/// One piece of a column, delta-encoded from `prev` (the piece before's last
/// value, 0 at the start of a column) and compressed as one zstd frame.
fn compress_piece(
    zstd: &mut zstd::bulk::Compressor<'static>,
    piece: &[i32],
    prev: &mut i32,
) -> Vec<u8> {
    let mut raw = Vec::with_capacity(piece.len() * 4);
    for &v in piece {
        raw.extend_from_slice(&v.wrapping_sub(*prev).to_le_bytes());
        *prev = v;
    }
    zstd.compress(&raw).expect("zstd compresses in memory")
}

/// A compressor as the writers use it: [`ZSTD_LEVEL`], [`ZSTD_WINDOW_LOG`].
fn compressor() -> std::io::Result<zstd::bulk::Compressor<'static>> {
    let mut zstd = zstd::bulk::Compressor::new(ZSTD_LEVEL)?;
    zstd.set_parameter(zstd::zstd_safe::CParameter::WindowLog(ZSTD_WINDOW_LOG))?;
    Ok(zstd)
}

/// Decodes and verifies a trace file's bytes; `file` labels errors.
pub fn decode(bytes: &[u8], file: &Path) -> Result<StoredTrace, TraceFileError> {
    decode_expecting(bytes, file, None)
}

/// A trace the caller already holds with its hash, to verify a decoded
/// trace against without hashing it again.
#[derive(Debug, Clone, Copy)]
pub struct Known<'a> {
    pub values: &'a [i32],
    /// `trace_hash(values)`.
    pub trace_hash: &'a str,
}

/// [`decode`], with the same result, for a caller that holds the values it
/// expects (the replay `check` compares the golden with): when the decoded
/// values are those, their hash is `known.trace_hash` and is not computed
/// again (a schema-4 golden's; an older golden's is FNV, computed).
pub fn decode_expecting(
    bytes: &[u8],
    file: &Path,
    known: Option<Known>,
) -> Result<StoredTrace, TraceFileError> {
    let corrupt = |what: String| TraceFileError::Corrupt {
        file: file.to_path_buf(),
        what,
    };
    if bytes.len() < MAGIC.len() + 4 + 8 || &bytes[..8] != MAGIC {
        return Err(corrupt(
            "not a drivebench trace: bad magic or too short".into(),
        ));
    }
    let (body, tail) = bytes.split_at(bytes.len() - 8);
    let stored = u64::from_le_bytes(tail.try_into().expect("8 bytes"));
    let Some(checksum) = checksum_kind(body, stored) else {
        return Err(corrupt("checksum mismatch".into()));
    };
    let mut at = 8usize;
    let mut take = |n: usize, what: &str| -> Result<&[u8], TraceFileError> {
        let s = body
            .get(at..at + n)
            .ok_or_else(|| corrupt(format!("{what} runs past the end")))?;
        at += n;
        Ok(s)
    };
    let len = u32::from_le_bytes(take(4, "header length")?.try_into().expect("4 bytes")) as usize;
    let header: TraceHeader = serde_json::from_slice(take(len, "header")?)
        .map_err(|e| corrupt(format!("header: {e}")))?;
    let kind = HashKind::of_schema(header.schema);
    if kind != checksum {
        return Err(corrupt(format!(
            "checksum mismatch: a {checksum:?} checksum in a schema-{} file",
            header.schema
        )));
    }
    let width = header.fields.len();
    // bound the claim by what the columns could hold before allocating
    let claimed = u128::from(header.frames) * width as u128 * 4;
    let holdable = u128::from(ZSTD_MAX_EXPANSION) * body.len() as u128;
    if claimed > holdable {
        return Err(corrupt(format!(
            "the header claims {} frames of {width} fields, more than a file of {} bytes can hold",
            header.frames,
            bytes.len()
        )));
    }
    let frames = header.frames as usize;
    // every column decoded and its length checked before the values are
    // allocated: what is held then is what the file really expands to
    let mut columns = Vec::with_capacity(width);
    let mut dctx = zstd::zstd_safe::DCtx::create();
    for f in &header.fields {
        let len =
            u32::from_le_bytes(take(4, "column length")?.try_into().expect("4 bytes")) as usize;
        let raw = decompress_column(&mut dctx, take(len, "column")?, frames)
            .map_err(|e| corrupt(format!("column {}: {e}", f.name)))?;
        if raw.len() != frames * 4 {
            return Err(corrupt(format!(
                "column {} has {} values, the header says {frames}",
                f.name,
                raw.len() / 4
            )));
        }
        columns.push(raw);
    }
    let mut values = vec![0i32; frames * width];
    for (j, raw) in columns.iter().enumerate() {
        let mut prev = 0i32;
        for (k, chunk) in raw.chunks_exact(4).enumerate() {
            prev = prev.wrapping_add(i32::from_le_bytes(chunk.try_into().expect("4 bytes")));
            values[k * width + j] = prev;
        }
    }
    let hash = match known {
        Some(k) if kind == HashKind::of_schema(TRACE_SCHEMA) && k.values == values.as_slice() => {
            k.trace_hash.to_string()
        }
        _ => kind.trace_hash(&values),
    };
    if hash != header.trace_hash {
        return Err(corrupt(
            "the values do not match the header's trace hash".into(),
        ));
    }
    Ok(StoredTrace { header, values })
}

/// Columns decoded side by side by [`read_if_same`]: each has its own
/// streaming decoder (its window is at most a few MiB, whatever the trace's
/// length), and a pass over the caller's row-major values serves them all.
const COLUMNS_AT_ONCE: usize = 8;
/// Frames decoded per column between comparisons.
const BLOCK_FRAMES: usize = 4096;

/// Whether `file` is a valid trace whose values are exactly `values`
/// (row-major, `width` fields, hashing to `trace_hash`): then its header,
/// found without holding the golden's values — the columns stream through
/// block by block, against the caller's. `Ok(None)` for anything else (a
/// value that differs, a shape that differs, a corrupt file): then
/// [`read_expecting`] gives the values to compare or the error, exactly as
/// [`read`] would. Errors reading the file are [`read`]'s.
pub fn read_if_same(
    file: &Path,
    values: &[i32],
    width: usize,
    trace_hash: &str,
) -> Result<Option<TraceHeader>, TraceFileError> {
    let bytes = std::fs::read(file).map_err(|source| TraceFileError::Read {
        file: file.to_path_buf(),
        source,
    })?;
    Ok(same_values(&bytes, values, width, trace_hash))
}

fn same_values(
    bytes: &[u8],
    values: &[i32],
    width: usize,
    trace_hash: &str,
) -> Option<TraceHeader> {
    use std::io::Read;
    if bytes.len() < MAGIC.len() + 4 + 8 || &bytes[..8] != MAGIC {
        return None;
    }
    let (body, tail) = bytes.split_at(bytes.len() - 8);
    let checksum = checksum_kind(body, u64::from_le_bytes(tail.try_into().ok()?))?;
    let mut at = 8usize;
    let mut take = |n: usize| -> Option<&[u8]> {
        let s = body.get(at..at.checked_add(n)?)?;
        at += n;
        Some(s)
    };
    let len = u32::from_le_bytes(take(4)?.try_into().ok()?) as usize;
    let header: TraceHeader = serde_json::from_slice(take(len)?).ok()?;
    let frames = usize::try_from(header.frames).ok()?;
    if HashKind::of_schema(header.schema) != checksum
        || header.fields.len() != width
        || width == 0
        || frames.checked_mul(width)? != values.len()
        || header.trace_hash != trace_hash
    {
        return None;
    }
    let mut packed = Vec::with_capacity(width);
    for _ in 0..width {
        let len = u32::from_le_bytes(take(4)?.try_into().ok()?) as usize;
        packed.push(take(len)?);
    }
    if at != body.len() {
        return None;
    }
    let mut buf = vec![0u8; BLOCK_FRAMES * 4];
    for group in (0..width).collect::<Vec<_>>().chunks(COLUMNS_AT_ONCE) {
        let mut decoders = group
            .iter()
            .map(|&j| zstd::stream::read::Decoder::with_buffer(packed[j]))
            .collect::<std::io::Result<Vec<_>>>()
            .ok()?;
        let mut prev = vec![0i32; group.len()];
        for k0 in (0..frames).step_by(BLOCK_FRAMES) {
            let n = BLOCK_FRAMES.min(frames - k0);
            for ((d, &j), p) in decoders.iter_mut().zip(group).zip(&mut prev) {
                d.read_exact(&mut buf[..n * 4]).ok()?;
                for (i, chunk) in buf[..n * 4].chunks_exact(4).enumerate() {
                    *p = p.wrapping_add(i32::from_le_bytes(chunk.try_into().expect("4 bytes")));
                    if *p != values[(k0 + i) * width + j] {
                        return None;
                    }
                }
            }
        }
        // and nothing more in any column
        for d in &mut decoders {
            if d.read(&mut buf[..1]).ok()? != 0 {
                return None;
            }
        }
    }
    Some(header)
}

/// A golden trace read a block of rows at a time, to compare with a replay
/// as it runs: each column through its own streaming zstd decoder on its
/// own handle of the file (a window of at most a few MiB each, whatever
/// the trace's length), so that nothing grows with the drive. Opened only
/// once the whole file's checksum holds and its layout is whole (the
/// header, one column per field, nothing after them); anything irregular
/// is `None`, for [`read`] to report exactly. The checksum is the kind
/// its header's schema says ([`HashKind::of_schema`]).
pub struct GoldenBlocks {
    header: TraceHeader,
    columns:
        Vec<zstd::stream::read::Decoder<'static, std::io::BufReader<std::io::Take<std::fs::File>>>>,
    prev: Vec<i32>,
    /// `prev` where the block being compared began.
    start: Vec<i32>,
    /// Frames not yet compared.
    left: u64,
    buf: Vec<u8>,
}

/// Bytes read at a time while a file's checksum is computed or its
/// columns copied.
const CHECKSUM_CHUNK: usize = 1 << 16;
/// Each column's read buffer.
const COLUMN_BUFFER: usize = 64 * 1024;

/// A golden trace file's header, once the whole file's checksum holds and
/// its layout is whole (the header, one column per field, nothing after
/// them), its columns not yet decompressed: what `check` needs of a golden
/// whose trace hash is the replay's ([`GoldenHead::blocks`] to read its
/// values). The checksum is the kind its header's schema says
/// ([`HashKind::of_schema`]); a file hand-edited with its checksum restated
/// passes it, which only decompressing its columns and hashing their values
/// against the header's `trace_hash` tells ([`read`], [`GoldenBlocks`]).
#[derive(Debug, Clone)]
pub struct GoldenHead {
    file: PathBuf,
    header: TraceHeader,
    /// Each column's offset and compressed length.
    columns: Vec<(u64, u64)>,
}

impl GoldenHead {
    /// Opens `file`; `None` when it is not a whole trace file whose
    /// checksum holds.
    pub fn open(file: &Path) -> Option<GoldenHead> {
        use std::io::{BufRead, BufReader, Read, Seek, SeekFrom};
        let mut f = std::fs::File::open(file).ok()?;
        let len = f.metadata().ok()?.len();
        if len < (MAGIC.len() + 4 + 8) as u64 {
            return None;
        }
        let body_len = len - 8;
        let mut start = [0u8; 12];
        f.read_exact(&mut start).ok()?;
        let header_len = u64::from(u32::from_le_bytes(start[8..].try_into().ok()?));
        if &start[..8] != MAGIC || 12 + header_len > body_len {
            return None;
        }
        let mut json = vec![0u8; usize::try_from(header_len).ok()?];
        f.read_exact(&mut json).ok()?;
        let header: TraceHeader = serde_json::from_slice(&json).ok()?;
        // the checksum over the whole body, of the schema's kind, before
        // anything else is trusted (as [`decode`] does), a buffer at a time
        // (a 4 h golden is tens of MB; hashed in the reader's buffer), the
        // columns' lengths read as they pass
        let mut hash = HashKind::of_schema(header.schema).hasher();
        hash.write_bytes(&start);
        hash.write_bytes(&json);
        let mut columns = Vec::with_capacity(header.fields.len());
        let mut at = 12 + header_len;
        let mut body = BufReader::with_capacity(CHECKSUM_CHUNK, (&mut f).take(body_len - at));
        for _ in &header.fields {
            let mut n = [0u8; 4];
            body.read_exact(&mut n).ok()?;
            hash.write_bytes(&n);
            let n = u64::from(u32::from_le_bytes(n));
            at = (at + 4).checked_add(n).filter(|&end| end <= body_len)?;
            columns.push((at - n, n));
            let mut left = n;
            while left > 0 {
                let buf = body.fill_buf().ok()?;
                if buf.is_empty() {
                    return None;
                }
                let k = buf.len().min(usize::try_from(left).unwrap_or(usize::MAX));
                hash.write_bytes(&buf[..k]);
                body.consume(k);
                left -= k as u64;
            }
        }
        if at != body_len || columns.is_empty() {
            return None;
        }
        drop(body);
        let mut tail = [0u8; 8];
        f.seek(SeekFrom::Start(body_len)).ok()?;
        f.read_exact(&mut tail).ok()?;
        if hash.value() != u64::from_le_bytes(tail) {
            return None;
        }
        Some(GoldenHead {
            file: file.to_path_buf(),
            header,
            columns,
        })
    }

    /// The file's header.
    pub fn header(&self) -> &TraceHeader {
        &self.header
    }

    /// The file's columns to stream, each through its own decoder on its
    /// own handle of the file; `None` when the file no longer opens.
    pub fn blocks(self) -> Option<GoldenBlocks> {
        use std::io::{BufReader, Read, Seek, SeekFrom};
        let mut columns = Vec::with_capacity(self.columns.len());
        for &(start, n) in &self.columns {
            let mut c = std::fs::File::open(&self.file).ok()?;
            c.seek(SeekFrom::Start(start)).ok()?;
            let reader = BufReader::with_capacity(COLUMN_BUFFER, c.take(n));
            columns.push(zstd::stream::read::Decoder::with_buffer(reader).ok()?);
        }
        Some(GoldenBlocks {
            prev: vec![0; columns.len()],
            start: Vec::new(),
            left: self.header.frames,
            header: self.header,
            columns,
            buf: Vec::new(),
        })
    }
}

impl GoldenBlocks {
    /// Opens `file`; `None` when it is not a whole, valid trace file
    /// ([`GoldenHead::open`], then its columns' decoders).
    pub fn open(file: &Path) -> Option<GoldenBlocks> {
        GoldenHead::open(file)?.blocks()
    }

    /// The file's header.
    pub fn header(&self) -> &TraceHeader {
        &self.header
    }

    /// Whether the golden's next rows are `rows` (row-major, as many fields
    /// as the golden has); they are passed either way.
    pub fn next_same(&mut self, rows: &[i32]) -> bool {
        self.next_compared(rows, None) == Some(true)
    }

    /// The golden's next rows held against `rows` (row-major, as many
    /// fields as the golden has), and passed: `Some(true)` when they are
    /// the same; `Some(false)` when they differ, the golden's rows then in
    /// `differing` (when given: what a drift report compares); `None` when
    /// the golden does not hold that many rows of that width, or its columns
    /// do not decode.
    pub fn next_compared(
        &mut self,
        rows: &[i32],
        differing: Option<&mut Vec<i32>>,
    ) -> Option<bool> {
        use std::io::Read;
        /// Rows compared column by column at a time: a tile of rows stays
        /// in cache while each column passes over it (a whole block's
        /// column walks each missed it: 2048 rows of 57 fields is 467 KB).
        const TILE: usize = 64;
        let width = self.columns.len();
        let n = rows.len() / width;
        if !rows.len().is_multiple_of(width) || n as u64 > self.left {
            return None;
        }
        if n == 0 {
            return Some(true);
        }
        self.left -= n as u64;
        // every column's deltas for these rows, column after column
        self.buf.resize(width * n * 4, 0);
        for (d, column) in self
            .columns
            .iter_mut()
            .zip(self.buf.chunks_exact_mut(n * 4))
        {
            d.read_exact(column).ok()?;
        }
        self.start.clone_from(&self.prev);
        // the golden's values are its deltas summed; the rows are the same
        // values exactly when their deltas are the golden's: each delta of
        // its own, no chain through a running sum, no branch per value
        let mut differ = 0i32;
        for start in (0..n).step_by(TILE) {
            let end = (start + TILE).min(n);
            let tile = &rows[start * width..end * width];
            let columns = self.buf.chunks_exact(n * 4);
            for (j, (column, p)) in columns.zip(&mut self.prev).enumerate() {
                let deltas = column[start * 4..end * 4].chunks_exact(4);
                let mut prev = *p;
                for (delta, row) in deltas.zip(tile.chunks_exact(width)) {
                    let delta = i32::from_le_bytes(delta.try_into().expect("4 bytes"));
                    differ |= row[j].wrapping_sub(prev) ^ delta;
                    prev = row[j];
                }
                *p = prev;
            }
            if differ != 0 {
                break;
            }
        }
        if differ == 0 {
            return Some(true);
        }
        // the golden's own rows, its deltas summed from where the block
        // began (the running values follow the golden, not the rows)
        let mut scratch = Vec::new();
        let golden = differing.unwrap_or(&mut scratch);
        golden.clear();
        golden.resize(n * width, 0);
        let columns = self.buf.chunks_exact(n * 4);
        for (j, (column, (p, start))) in columns
            .zip(self.prev.iter_mut().zip(&self.start))
            .enumerate()
        {
            let mut v = *start;
            for (delta, row) in column.chunks_exact(4).zip(golden.chunks_exact_mut(width)) {
                v = v.wrapping_add(i32::from_le_bytes(delta.try_into().expect("4 bytes")));
                row[j] = v;
            }
            *p = v;
        }
        Some(false)
    }

    /// Frames of the golden not yet passed.
    pub fn left(&self) -> u64 {
        self.left
    }

    /// The golden's next `n` rows (row-major) into `rows`, or false when
    /// its columns do not hold them.
    pub fn next_rows(&mut self, n: usize, rows: &mut Vec<i32>) -> bool {
        use std::io::Read;
        let width = self.columns.len();
        if n as u64 > self.left {
            return false;
        }
        self.left -= n as u64;
        rows.clear();
        rows.resize(n * width, 0);
        self.buf.resize(n * 4, 0);
        for (j, (d, p)) in self.columns.iter_mut().zip(&mut self.prev).enumerate() {
            if d.read_exact(&mut self.buf).is_err() {
                return false;
            }
            for (chunk, row) in self.buf.chunks_exact(4).zip(rows.chunks_exact_mut(width)) {
                *p = p.wrapping_add(i32::from_le_bytes(chunk.try_into().expect("4 bytes")));
                row[j] = *p;
            }
        }
        true
    }

    /// Whether every frame the header claims was passed and the columns
    /// hold nothing more.
    pub fn at_end(&mut self) -> bool {
        use std::io::Read;
        let mut b = [0u8; 1];
        self.left == 0
            && self
                .columns
                .iter_mut()
                .all(|d| matches!(d.read(&mut b), Ok(0)))
    }
}

/// One column's bytes, at most one more than `frames` values' worth: the
/// buffer grows with what the stream really holds, never to a claimed size.
/// One decompression context serves every column of a file.
fn decompress_column(
    dctx: &mut zstd::zstd_safe::DCtx<'static>,
    packed: &[u8],
    frames: usize,
) -> std::io::Result<Vec<u8>> {
    use std::io::Read;
    dctx.reset(zstd::zstd_safe::ResetDirective::SessionOnly)
        .map_err(|code| std::io::Error::other(zstd::zstd_safe::get_error_name(code)))?;
    let mut raw = Vec::new();
    zstd::stream::read::Decoder::with_context(packed, dctx)
        .take(frames as u64 * 4 + 1)
        .read_to_end(&mut raw)?;
    Ok(raw)
}

/// A trace file written while the trace is made, byte for byte what
/// [`encode`] writes of the whole trace, holding one piece of each column
/// ([`PIECE_FRAMES`] frames) instead of the whole trace. The rows are
/// delta-encoded per column as they come; each column's piece is
/// compressed, as [`encode`] compresses it, into an unnamed temporary file
/// (removed as soon as it is opened: nothing is left behind, whatever
/// happens); [`TraceWriter::finish`], once the header (frame count, trace
/// hash, events) is known, copies each column's pieces in turn into the
/// trace file.
pub struct TraceWriter {
    width: usize,
    spill: std::fs::File,
    /// Bytes spilled so far.
    spilled: u64,
    /// Each column's pieces: offset in the spill and length.
    pieces: Vec<Vec<(u64, u32)>>,
    rows: Vec<i32>,
    prev: Vec<i32>,
    frames: u64,
    zstd: zstd::bulk::Compressor<'static>,
    column: Vec<i32>,
}

impl std::fmt::Debug for TraceWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TraceWriter")
            .field("width", &self.width)
            .field("frames", &self.frames)
            .finish_non_exhaustive()
    }
}

impl TraceWriter {
    /// A writer of a trace of `width` fields; its spill goes to the
    /// system's temporary directory, else to `dir`.
    pub fn new(width: usize, dir: &Path) -> std::io::Result<TraceWriter> {
        Ok(TraceWriter {
            width,
            spill: crate::util::spill::unnamed_file(dir)?,
            spilled: 0,
            pieces: vec![Vec::new(); width],
            rows: Vec::with_capacity(width * PIECE_FRAMES),
            prev: vec![0; width],
            frames: 0,
            zstd: compressor()?,
            column: Vec::with_capacity(PIECE_FRAMES),
        })
    }

    /// The next rows, row-major.
    pub fn rows(&mut self, rows: &[i32]) -> std::io::Result<()> {
        let width = self.width.max(1);
        let mut rest = rows;
        while !rest.is_empty() {
            let room = width * PIECE_FRAMES - self.rows.len();
            let (now, later) = rest.split_at(room.min(rest.len()));
            self.rows.extend_from_slice(now);
            rest = later;
            if self.rows.len() == width * PIECE_FRAMES {
                self.spill_piece()?;
            }
        }
        Ok(())
    }

    /// The rows held, as one piece per column (none when no row is held:
    /// [`encode`] makes no empty piece).
    fn spill_piece(&mut self) -> std::io::Result<()> {
        use std::os::unix::fs::FileExt;
        if self.width == 0 || self.rows.is_empty() {
            self.rows.clear();
            return Ok(());
        }
        let n = self.rows.len() / self.width;
        for j in 0..self.width {
            self.column.clear();
            self.column
                .extend(self.rows.iter().skip(j).step_by(self.width).copied());
            let packed = compress_piece(&mut self.zstd, &self.column, &mut self.prev[j]);
            self.spill.write_all_at(&packed, self.spilled)?;
            self.pieces[j].push((self.spilled, packed.len() as u32));
            self.spilled += packed.len() as u64;
        }
        self.frames += n as u64;
        self.rows.clear();
        Ok(())
    }

    /// Frames passed so far.
    pub fn frames(&self) -> u64 {
        self.frames + (self.rows.len() / self.width.max(1)) as u64
    }

    /// Writes the trace file at `file`, atomically, with `header` (whose
    /// frames and fields must be the rows passed).
    pub fn finish(mut self, file: &Path, header: &TraceHeader) -> Result<(), TraceFileError> {
        let write_error = |source| TraceFileError::Write {
            file: file.to_path_buf(),
            source,
        };
        self.spill_piece().map_err(write_error)?;
        if header.frames != self.frames || header.fields.len() != self.width {
            return Err(write_error(std::io::Error::other(format!(
                "the header claims {} frames of {} fields, {} frames of {} were written",
                header.frames,
                header.fields.len(),
                self.frames,
                self.width
            ))));
        }
        write_atomic_with(file, |f| self.write_to(f, header)).map_err(write_error)
    }

    fn write_to(&self, f: &mut std::fs::File, header: &TraceHeader) -> std::io::Result<()> {
        use std::io::{Read, Seek, SeekFrom, Write};
        use std::os::unix::fs::FileExt;
        let json = serde_json::to_vec(header).expect("a header serialises");
        let mut out = std::io::BufWriter::with_capacity(1 << 16, &*f);
        out.write_all(MAGIC)?;
        out.write_all(&(json.len() as u32).to_le_bytes())?;
        out.write_all(&json)?;
        let mut at = (MAGIC.len() + 4 + json.len()) as u64;
        let mut packed = Vec::new();
        for pieces in &self.pieces {
            let len: u64 = pieces.iter().map(|&(_, n)| n as u64).sum();
            let len = u32::try_from(len).map_err(|_| {
                std::io::Error::other(format!("a column of {len} bytes: over 4 GiB"))
            })?;
            out.write_all(&len.to_le_bytes())?;
            for &(off, n) in pieces {
                packed.resize(n as usize, 0);
                self.spill.read_exact_at(&mut packed, off)?;
                out.write_all(&packed)?;
            }
            at += 4 + len as u64;
        }
        out.flush()?;
        drop(out);
        // the checksum over everything written, read back (encode's kind)
        let mut hash = HashKind::of_schema(header.schema).hasher();
        f.seek(SeekFrom::Start(0))?;
        let mut chunk = vec![0u8; CHECKSUM_CHUNK];
        let mut body = (&*f).take(at);
        loop {
            let n = body.read(&mut chunk)?;
            if n == 0 {
                break;
            }
            hash.write_bytes(&chunk[..n]);
        }
        f.seek(SeekFrom::Start(at))?;
        f.write_all(&hash.value().to_le_bytes())
    }
}

/// The header of the valid trace file `file` and its values' trace hash
/// as this drivebench writes it ([`trace_hash`]), streaming (its values
/// are not held): the file's checksum, layout, column lengths and stored
/// trace hash verified as [`decode`] does. `None` when any does not hold
/// (then [`read`] gives the error).
pub fn rehash(file: &Path) -> Option<(TraceHeader, String)> {
    let mut g = GoldenBlocks::open(file)?;
    let mut stored = HashKind::of_schema(g.header.schema).hasher();
    let mut now = Xxh3::new();
    let mut rows = Vec::new();
    while g.left > 0 {
        let n = g.left.min(BLOCK_FRAMES as u64) as usize;
        if !g.next_rows(n, &mut rows) {
            return None;
        }
        stored.write_i32s(&rows);
        now.write_i32s(&rows);
    }
    let same = g.at_end() && format!("{:016x}", stored.value()) == g.header.trace_hash;
    same.then(|| (g.header, now.hex()))
}

/// Rewrites the trace file `file` with `header` in place of its own (the
/// same frames and fields: a header brought up to date), its columns
/// copied byte for byte and the checksum of `header`'s schema's kind
/// computed over what is written; atomically, streaming (a buffer held,
/// not the trace).
pub fn rewrite_header(file: &Path, header: &TraceHeader) -> Result<(), TraceFileError> {
    use std::io::{Read, Seek, SeekFrom, Write};
    let corrupt = |what: &str| TraceFileError::Corrupt {
        file: file.to_path_buf(),
        what: what.to_string(),
    };
    let read_error = |source| TraceFileError::Read {
        file: file.to_path_buf(),
        source,
    };
    let g = GoldenBlocks::open(file).ok_or_else(|| corrupt("not a whole trace file"))?;
    if g.header.frames != header.frames || g.header.fields != header.fields {
        return Err(corrupt("the new header is of another shape"));
    }
    let mut old = std::fs::File::open(file).map_err(read_error)?;
    let len = old.metadata().map_err(read_error)?.len();
    let mut b = [0u8; 4];
    old.seek(SeekFrom::Start(8))
        .and_then(|_| old.read_exact(&mut b))
        .map_err(read_error)?;
    let columns_at = 12 + u64::from(u32::from_le_bytes(b));
    let columns_len = len - 8 - columns_at;
    old.seek(SeekFrom::Start(columns_at)).map_err(read_error)?;
    let json = serde_json::to_vec(header).expect("a header serialises");
    let mut hash = HashKind::of_schema(header.schema).hasher();
    write_atomic_with(file, |f| {
        let mut out = std::io::BufWriter::with_capacity(1 << 16, f);
        let mut put = |bytes: &[u8]| {
            hash.write_bytes(bytes);
            out.write_all(bytes)
        };
        put(MAGIC)?;
        put(&(json.len() as u32).to_le_bytes())?;
        put(&json)?;
        let mut chunk = vec![0u8; CHECKSUM_CHUNK];
        let mut columns = (&mut old).take(columns_len);
        loop {
            let n = columns.read(&mut chunk)?;
            if n == 0 {
                break;
            }
            put(&chunk[..n])?;
        }
        out.write_all(&hash.value().to_le_bytes())?;
        out.flush()
    })
    .map_err(|source| TraceFileError::Write {
        file: file.to_path_buf(),
        source,
    })
}

/// Reads and verifies a trace file.
pub fn read(file: &Path) -> Result<StoredTrace, TraceFileError> {
    read_expecting(file, None)
}

/// [`read`] with [`decode_expecting`].
pub fn read_expecting(file: &Path, known: Option<Known>) -> Result<StoredTrace, TraceFileError> {
    let bytes = std::fs::read(file).map_err(|source| TraceFileError::Read {
        file: file.to_path_buf(),
        source,
    })?;
    decode_expecting(&bytes, file, known)
}

/// Writes a trace file atomically.
pub fn write(file: &Path, header: &TraceHeader, values: &[i32]) -> Result<(), TraceFileError> {
    write_atomic(file, &encode(header, values)).map_err(|source| TraceFileError::Write {
        file: file.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> (TraceHeader, Vec<i32>) {
        let values: Vec<i32> = (0..300).map(|k| (k * 7919) % 1000 - 500).collect();
        let header = TraceHeader {
            schema: TRACE_SCHEMA,
            recording: "r".into(),
            recording_hash: "0".into(),
            pipeline: "kf5".into(),
            frames: 100,
            fields: ["a", "b", "c"]
                .iter()
                .map(|n| FieldHeader {
                    name: n.to_string(),
                    format: "I14Q18".into(),
                    unit: "rpm".into(),
                })
                .collect(),
            trace_hash: trace_hash(&values),
            calibration_hash: "0".into(),
            events: 0,
            made_from: None,
        };
        (header, values)
    }

    /// A trace of 1000 frames of [`sample`]'s fields written to a file in
    /// a directory of its own (`label`): the directory, the file, the
    /// values and the width.
    fn long_sample(label: &str) -> (PathBuf, PathBuf, Vec<i32>, usize) {
        let (mut header, _) = sample();
        let width = header.fields.len();
        let frames = 1000;
        let values: Vec<i32> = (0..frames * width)
            .map(|i| ((i as i64 * 2_654_435_761) % 100_003) as i32 - 50_000)
            .collect();
        header.frames = frames as u64;
        header.trace_hash = trace_hash(&values);
        let dir = std::env::temp_dir().join(format!("{label}_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("t.dbtrace");
        write(&file, &header, &values).unwrap();
        (dir, file, values, width)
    }

    /// `values` with one value moved by `by`, at each place a comparison
    /// in blocks of `block` rows of `width` could miss: the first value, a
    /// row past a tile, the last row of the first block and the first of
    /// the next, the last value. With the index moved.
    fn one_off(
        values: &[i32],
        width: usize,
        block: usize,
        by: i32,
    ) -> impl Iterator<Item = (usize, Vec<i32>)> + '_ {
        let places = [
            0,
            1,
            64 * width + 2,
            (block - 1) * width + 1,
            block * width,
            values.len() - 1,
        ];
        places.into_iter().map(move |at| {
            let mut off = values.to_vec();
            off[at] = off[at].wrapping_add(by);
            (at, off)
        })
    }

    /// `next_same` holds a golden against blocks of rows: equal blocks
    /// pass, and one value off anywhere (any column, any row of a block
    /// longer than a tile of the comparison) fails that block.
    #[test]
    fn next_same_passes_the_same_rows_and_fails_one_value_off() {
        let (dir, file, values, width) = long_sample("next_same");
        let blocks = |values: &[i32]| {
            let mut g = GoldenBlocks::open(&file).expect("a valid trace");
            let ok = values.chunks(600 * width).all(|b| g.next_same(b));
            ok && g.at_end()
        };
        assert!(blocks(&values));
        // no rows (a replay that stopped before its first frame) are the
        // golden's next none
        let mut g = GoldenBlocks::open(&file).expect("a valid trace");
        assert!(g.next_same(&[]));
        for (at, off) in one_off(&values, width, 600, 1) {
            assert!(!blocks(&off), "one value off at {at} passed");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// `next_compared` gives the golden's own rows of a block that differs
    /// (whatever column and row differ), and the blocks after it compare
    /// from the golden's values, not the differing rows'.
    #[test]
    fn next_compared_gives_the_goldens_rows_of_a_block_that_differs() {
        let (dir, file, values, width) = long_sample("next_compared");
        let frames = values.len() / width;
        for (at, off) in one_off(&values, width, 300, 7) {
            let mut g = GoldenBlocks::open(&file).expect("a valid trace");
            let mut rows = Vec::new();
            let mut seen = Vec::new();
            for (now, golden) in off.chunks(300 * width).zip(values.chunks(300 * width)) {
                match g.next_compared(now, Some(&mut rows)) {
                    Some(true) => assert_eq!(now, golden, "{at}"),
                    Some(false) => {
                        assert_eq!(rows, golden, "{at}");
                        seen.push(at / (300 * width));
                    }
                    None => panic!("{at}: the golden holds these rows"),
                }
            }
            assert_eq!(seen, vec![at / (300 * width)]);
            assert!(g.at_end() && g.left() == 0);
        }
        // more rows than the golden has left, or of another width: None
        let mut g = GoldenBlocks::open(&file).expect("a valid trace");
        assert_eq!(g.next_compared(&values[..width + 1], None), None);
        assert_eq!(g.next_compared(&vec![0; (frames + 1) * width], None), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn same_values_streams_only_a_golden_the_values_reproduce() {
        // several blocks and more columns than are decoded at once
        let frames = BLOCK_FRAMES * 2 + 7;
        let width = COLUMNS_AT_ONCE + 3;
        let values: Vec<i32> = (0..frames * width)
            .map(|i| (i as i32).wrapping_mul(-1_640_531_535) >> 7)
            .collect();
        let mut header = sample().0;
        header.frames = frames as u64;
        header.fields = (0..width)
            .map(|j| FieldHeader {
                name: format!("f{j}"),
                format: "I14Q18".into(),
                unit: "rpm".into(),
            })
            .collect();
        header.trace_hash = trace_hash(&values);
        let bytes = encode(&header, &values);
        let h = &header.trace_hash;
        assert_eq!(same_values(&bytes, &values, width, h), Some(header.clone()));
        // a value moved, in the last block of the last column
        let mut moved = values.clone();
        *moved.last_mut().unwrap() += 1;
        assert_eq!(
            same_values(&bytes, &moved, width, &trace_hash(&moved)),
            None
        );
        // a shape that differs, a hash that differs, a corrupt byte
        assert_eq!(same_values(&bytes, &values[width..], width, h), None);
        assert_eq!(same_values(&bytes, &values, width - 1, h), None);
        assert_eq!(same_values(&bytes, &values, width, "0"), None);
        let mut bad = bytes.clone();
        let at = bad.len() / 2;
        bad[at] ^= 1;
        assert_eq!(same_values(&bad, &values, width, h), None);
        assert!(decode(&bad, Path::new("x")).is_err());
        // and decode agrees it holds exactly these values
        let known = Known {
            values: &values,
            trace_hash: h,
        };
        assert_eq!(
            decode_expecting(&bytes, Path::new("x"), Some(known)).unwrap(),
            decode(&bytes, Path::new("x")).unwrap()
        );
    }

    /// Every column of a long trace decodes within the window the writer
    /// promises, so streaming all columns at once stays small.
    #[test]
    fn columns_are_written_with_a_small_window() {
        use std::io::Read;
        let frames = 200_000; // 800 KB per column: beyond the window
        let values: Vec<i32> = (0..frames as i32)
            .map(|k| k.wrapping_mul(-1_640_531_535) >> 11)
            .collect();
        let mut header = sample().0;
        header.frames = frames as u64;
        header.fields.truncate(1);
        header.trace_hash = trace_hash(&values);
        let bytes = encode(&header, &values);
        let len = u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize;
        let at = 12 + len + 4;
        let column = &bytes[at..bytes.len() - 8];
        let mut d = zstd::stream::read::Decoder::new(column).unwrap();
        d.window_log_max(ZSTD_WINDOW_LOG).unwrap();
        let mut raw = Vec::new();
        d.read_to_end(&mut raw).unwrap();
        assert_eq!(raw.len(), frames * 4);
        assert_eq!(decode(&bytes, Path::new("t")).unwrap().values, values);
    }

    /// What [`TraceWriter`] writes, rows passed in uneven blocks, is
    /// [`encode`]'s bytes: for the shipped goldens, and for lengths at and
    /// around zstd's blocks (128 KiB: 32768 frames) and its pieces
    /// ([`PIECE_FRAMES`]).
    #[test]
    fn a_trace_written_streaming_is_encodes_bytes() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let dir = std::env::temp_dir().join(format!("trace_writer_{}", std::process::id()));
        let out = dir.join("t.dbtrace");
        let write = |header: &TraceHeader, values: &[i32], step: usize| {
            let width = header.fields.len();
            let mut w = TraceWriter::new(width, &dir).unwrap();
            for rows in values.chunks(width * step) {
                w.rows(rows).unwrap();
            }
            w.finish(&out, header).unwrap();
            std::fs::read(&out).unwrap()
        };
        let goldens = [
            "gradient_5deg_10m/kf5-rls",
            "coastdown/kf4",
            "csv_speed_wave/kf6",
        ];
        for g in goldens {
            let file = root.join(format!("golden/{g}.dbtrace"));
            let bytes = std::fs::read(&file).unwrap();
            let t = decode(&bytes, &file).unwrap();
            assert!(write(&t.header, &t.values, 2048) == bytes, "{g}");
        }
        let (mut header, _) = sample();
        let p = PIECE_FRAMES;
        for frames in [0usize, 1, 32768, 32769, p - 1, p, p + 1, 2 * p + 3] {
            let values: Vec<i32> = (0..frames * 3)
                .map(|k| ((k as i64 * 7919) % 100_003) as i32 * (k as i32 % 7))
                .collect();
            header.frames = frames as u64;
            header.trace_hash = trace_hash(&values);
            for step in [1000, 8192] {
                assert!(
                    write(&header, &values, step) == encode(&header, &values),
                    "{frames} frames"
                );
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A header rewritten streaming is the file [`encode`] writes with it,
    /// from a schema-3 file (FNV) to schema 4 (XXH3), the hash recomputed
    /// by [`rehash`]; a file whose values do not match its hash is refused.
    #[test]
    fn a_header_is_rewritten_streaming() {
        let dir = std::env::temp_dir().join(format!("rewrite_header_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("t.dbtrace");
        let frames = BLOCK_FRAMES + 5;
        let values: Vec<i32> = (0..frames * 3).map(|k| (k as i32 * 7919) % 1000).collect();
        let (mut old, _) = sample();
        old.schema = 3;
        old.frames = frames as u64;
        old.trace_hash = HashKind::Fnv1a.trace_hash(&values);
        write(&file, &old, &values).unwrap();
        let (header, hash) = rehash(&file).unwrap();
        assert_eq!((header, hash.clone()), (old.clone(), trace_hash(&values)));
        let mut new = old.clone();
        new.schema = TRACE_SCHEMA;
        new.trace_hash = hash;
        rewrite_header(&file, &new).unwrap();
        assert!(std::fs::read(&file).unwrap() == encode(&new, &values));
        old.trace_hash = "0".into();
        write(&file, &old, &values).unwrap();
        assert_eq!(rehash(&file), None);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn round_trip() {
        let (h, v) = sample();
        let bytes = encode(&h, &v);
        let t = decode(&bytes, Path::new("t.dbtrace")).unwrap();
        assert_eq!(t.header, h);
        assert_eq!(t.values, v);
    }

    /// A golden's head opens only when its checksum and layout hold, and
    /// the checksum is all it verifies: a value edited with the checksum
    /// restated opens (what `check --verify-golden` reads the columns for).
    #[test]
    fn a_head_opens_only_a_whole_file_and_trusts_its_checksum() {
        let (dir, file, mut values, _) = long_sample("golden_head");
        let header = read(&file).unwrap().header;
        let head = GoldenHead::open(&file).expect("a whole file");
        assert_eq!(head.header(), &header);
        let bytes = std::fs::read(&file).unwrap();
        let other = dir.join("u.dbtrace");
        let mut flipped = bytes.clone();
        let mid = flipped.len() / 2;
        flipped[mid] ^= 0x40;
        // a byte past the last column, the checksum restated over it
        let mut longer = bytes[..bytes.len() - 8].to_vec();
        longer.push(0);
        let checksum = HashKind::of_schema(TRACE_SCHEMA).checksum(&longer);
        longer.extend_from_slice(&checksum.to_le_bytes());
        for broken in [
            &bytes[..bytes.len() - 1],
            &bytes[..bytes.len() / 2],
            &flipped,
            &longer,
        ] {
            std::fs::write(&other, broken).unwrap();
            assert!(GoldenHead::open(&other).is_none());
        }
        values[17] += 1;
        write(&other, &header, &values).unwrap();
        assert!(read(&other).is_err());
        assert!(GoldenHead::open(&other).is_some());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn truncation_and_corruption_are_reported() {
        let (h, v) = sample();
        let bytes = encode(&h, &v);
        for cut in [bytes.len() - 1, bytes.len() / 2, 10] {
            let e = decode(&bytes[..cut], Path::new("t.dbtrace"))
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("t.dbtrace") && e.contains("corrupt or truncated"),
                "{e}"
            );
        }
        let mut flipped = bytes.clone();
        let mid = flipped.len() / 2;
        flipped[mid] ^= 0x40;
        let e = decode(&flipped, Path::new("t.dbtrace"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("checksum"), "{e}");
    }

    #[test]
    fn a_frame_count_no_file_could_hold_is_refused_before_allocation() {
        let (mut h, v) = sample();
        h.frames = 1_000_000_000_000_000;
        let e = decode(&encode(&h, &v), Path::new("t.dbtrace"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("claims 1000000000000000 frames"), "{e}");
        // a claim the file could hold but its columns do not
        h.frames = 100_000;
        let e = decode(&encode(&h, &v), Path::new("t.dbtrace"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("column a has 100 values, the header says 100000"),
            "{e}"
        );
    }

    /// A schema-1 file (no schema, no recording hash, FNV-1a hashes) still
    /// decodes; a schema-3 one too, with its FNV checksum; a checksum of
    /// the other kind than the schema says is refused.
    #[test]
    fn older_schemas_still_decode() {
        let (mut h, v) = sample();
        h.schema = 3;
        h.trace_hash = HashKind::Fnv1a.trace_hash(&v);
        let bytes = encode(&h, &v);
        assert_eq!(decode(&bytes, Path::new("t.dbtrace")).unwrap().header, h);
        let body = &bytes[..bytes.len() - 8];
        let mut other = body.to_vec();
        other.extend_from_slice(&xxh3(body).to_le_bytes());
        let e = decode(&other, Path::new("t.dbtrace")).unwrap_err();
        assert!(e.to_string().contains("checksum mismatch"), "{e}");
        let json = serde_json::to_string(&h).unwrap();
        let old = json
            .replace("\"schema\":3,", "")
            .replace("\"recording_hash\":\"0\",", "");
        let mut out = bytes[..8].to_vec();
        out.extend_from_slice(&(old.len() as u32).to_le_bytes());
        out.extend_from_slice(old.as_bytes());
        out.extend_from_slice(&bytes[12 + json.len()..bytes.len() - 8]);
        let sum = fnv1a(out.iter().copied());
        out.extend_from_slice(&sum.to_le_bytes());
        let t = decode(&out, Path::new("t.dbtrace")).unwrap();
        assert_eq!((t.header.schema, t.header.recording_hash.as_str()), (1, ""));
    }
}
