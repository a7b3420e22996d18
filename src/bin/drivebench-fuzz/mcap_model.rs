//! MCAP as records, for structure-aware mutation: the record stream
//! (opcode u8, length u64 LE, body), chunk contents after decompression,
//! and a writer that fixes what the mutations break (chunk CRCs and sizes,
//! the chunk and metadata indexes, the summary offsets, the data-section
//! CRC in DataEnd and the summary CRC in the Footer) so that mutations
//! reach past the reader's checks. See the MCAP specification
//! (<https://mcap.dev/spec>).

use rand::Rng;

use crate::mutate::{havoc, interesting, mutate_bytes, replace_number, FuzzRng};

pub const MAGIC: [u8; 8] = [0x89, b'M', b'C', b'A', b'P', 0x30, b'\r', b'\n'];
const FOOTER: u8 = 0x02;
const MESSAGE: u8 = 0x05;
const CHUNK: u8 = 0x06;
const MESSAGE_INDEX: u8 = 0x07;
const CHUNK_INDEX: u8 = 0x08;
const METADATA: u8 = 0x0C;
const METADATA_INDEX: u8 = 0x0D;
const SUMMARY_OFFSET: u8 = 0x0E;
const DATA_END: u8 = 0x0F;

/// One record; `len` overrides the length written (a broken length field).
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    pub op: u8,
    pub body: Vec<u8>,
    pub len: Option<u64>,
}

/// A file: the data section (Header first, DataEnd excluded) and the
/// summary section (Footer excluded). A section whose records do not parse
/// (a broken length field) is kept as raw bytes, so that the minimiser can
/// still reduce the rest around it.
#[derive(Debug, Clone, PartialEq)]
pub struct Mcap {
    pub data: Vec<Record>,
    pub data_raw: Option<Vec<u8>>,
    pub summary: Vec<Record>,
    pub summary_raw: Option<Vec<u8>>,
    /// Rewrite the chunk and metadata indexes and summary offsets to match
    /// the data section (else they are written as they are).
    pub fix_indexes: bool,
    /// Recompute the DataEnd and Footer CRCs.
    pub fix_crcs: bool,
}

/// Parses a record stream; `None` unless it is whole records exactly.
pub fn parse_records(b: &[u8]) -> Option<Vec<Record>> {
    let mut out = Vec::new();
    let mut at = 0usize;
    while at < b.len() {
        let op = *b.get(at)?;
        let len = u64::from_le_bytes(b.get(at + 1..at + 9)?.try_into().ok()?);
        let end = (at + 9).checked_add(usize::try_from(len).ok()?)?;
        out.push(Record {
            op,
            body: b.get(at + 9..end)?.to_vec(),
            len: None,
        });
        at = end;
    }
    Some(out)
}

/// Writes records as a stream.
pub fn write_records(out: &mut Vec<u8>, records: &[Record]) {
    for r in records {
        write_record(out, r);
    }
}

fn write_record(out: &mut Vec<u8>, r: &Record) {
    out.push(r.op);
    out.extend_from_slice(&r.len.unwrap_or(r.body.len() as u64).to_le_bytes());
    out.extend_from_slice(&r.body);
}

impl Mcap {
    /// Parses a complete file (magic, records, DataEnd, summary, Footer,
    /// magic).
    pub fn parse(bytes: &[u8]) -> Option<Mcap> {
        if bytes.len() < 16 || !bytes.starts_with(&MAGIC) || !bytes.ends_with(&MAGIC) {
            return None;
        }
        let whole = parse_records(&bytes[8..bytes.len() - 8]).and_then(|mut records| {
            let end = records.iter().position(|r| r.op == DATA_END)?;
            if records.last()?.op != FOOTER {
                return None;
            }
            records.pop();
            let summary = records.split_off(end + 1);
            records.pop();
            Some(Mcap {
                data: records,
                data_raw: None,
                summary,
                summary_raw: None,
                fix_indexes: true,
                fix_crcs: true,
            })
        });
        whole.or_else(|| Mcap::parse_around(bytes))
    }

    /// The sections as the Footer places them, raw where their records do
    /// not parse.
    fn parse_around(bytes: &[u8]) -> Option<Mcap> {
        let footer = bytes.len().checked_sub(8 + 29)?;
        if bytes[footer] != FOOTER {
            return None;
        }
        let start = usize::try_from(u64::from_le_bytes(
            bytes[footer + 9..footer + 17].try_into().ok()?,
        ))
        .ok()?;
        if start < 8 + 13 || start > footer || bytes[start - 13] != DATA_END {
            return None;
        }
        let data = &bytes[8..start - 13];
        let summary = &bytes[start..footer];
        let (d, s) = (parse_records(data), parse_records(summary));
        Some(Mcap {
            data_raw: d.is_none().then(|| data.to_vec()),
            data: d.unwrap_or_default(),
            summary_raw: s.is_none().then(|| summary.to_vec()),
            summary: s.unwrap_or_default(),
            fix_indexes: true,
            fix_crcs: true,
        })
    }

    /// The file's bytes, with the fix-ups `fix_indexes` and `fix_crcs` ask
    /// for.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = MAGIC.to_vec();
        let mut chunks: Vec<ChunkPlace> = Vec::new();
        let mut metas: Vec<(u64, u64, Vec<u8>)> = Vec::new();
        if let Some(raw) = &self.data_raw {
            out.extend_from_slice(raw);
        }
        for r in &self.data {
            let start = out.len() as u64;
            write_record(&mut out, r);
            let total = out.len() as u64 - start;
            match r.op {
                CHUNK => chunks.push(ChunkPlace {
                    start,
                    len: total,
                    body: r.body.clone(),
                    indexes: Vec::new(),
                    index_len: 0,
                }),
                MESSAGE_INDEX => {
                    if let (Some(c), Some(id)) = (chunks.last_mut(), r.body.get(..2)) {
                        c.indexes.push((u16::from_le_bytes([id[0], id[1]]), start));
                        c.index_len += total;
                    }
                }
                METADATA => metas.push((start, total, read_str(&r.body, 0).unwrap_or_default())),
                _ => {}
            }
        }
        let crc = if self.fix_crcs {
            crc32fast::hash(&out)
        } else {
            0
        };
        write_record(
            &mut out,
            &Record {
                op: DATA_END,
                body: crc.to_le_bytes().to_vec(),
                len: None,
            },
        );
        let summary_start = out.len() as u64;
        let (mut chunk_k, mut meta_k) = (0, 0);
        let mut groups: Vec<(u8, u64, u64)> = Vec::new();
        if let Some(raw) = &self.summary_raw {
            out.extend_from_slice(raw);
        }
        for r in self
            .summary
            .iter()
            .filter(|r| r.op != SUMMARY_OFFSET || !self.fix_indexes)
        {
            let mut r = r.clone();
            if self.fix_indexes && r.op == CHUNK_INDEX && chunk_k < chunks.len() {
                r.body = chunks[chunk_k].index_body();
                chunk_k += 1;
            } else if self.fix_indexes && r.op == METADATA_INDEX && meta_k < metas.len() {
                let (at, len, name) = &metas[meta_k];
                r.body = [at.to_le_bytes(), len.to_le_bytes()].concat();
                push_str(&mut r.body, name);
                meta_k += 1;
            }
            let start = out.len() as u64;
            write_record(&mut out, &r);
            match groups.last_mut() {
                Some(g) if g.0 == r.op => g.2 = out.len() as u64,
                _ => groups.push((r.op, start, out.len() as u64)),
            }
        }
        let has_offsets = self.summary.iter().any(|r| r.op == SUMMARY_OFFSET);
        let offsets_start = if has_offsets { out.len() as u64 } else { 0 };
        if has_offsets && self.fix_indexes {
            for (op, start, end) in groups {
                let mut body = vec![op];
                body.extend_from_slice(&start.to_le_bytes());
                body.extend_from_slice(&(end - start).to_le_bytes());
                write_record(
                    &mut out,
                    &Record {
                        op: SUMMARY_OFFSET,
                        body,
                        len: None,
                    },
                );
            }
        }
        let crc_from = out.len();
        let empty = self.summary.is_empty() && self.summary_raw.as_ref().is_none_or(Vec::is_empty);
        let summary_start = if empty { 0 } else { summary_start };
        let mut footer = summary_start.to_le_bytes().to_vec();
        footer.extend_from_slice(&offsets_start.to_le_bytes());
        out.push(FOOTER);
        out.extend_from_slice(&20u64.to_le_bytes());
        out.extend_from_slice(&footer);
        let from = if summary_start == 0 {
            crc_from
        } else {
            summary_start as usize
        };
        let crc = if self.fix_crcs {
            crc32fast::hash(&out[from..])
        } else {
            0
        };
        out.extend_from_slice(&crc.to_le_bytes());
        out.extend_from_slice(&MAGIC);
        out
    }
}

/// Where a chunk landed, for its index record.
struct ChunkPlace {
    start: u64,
    len: u64,
    body: Vec<u8>,
    indexes: Vec<(u16, u64)>,
    index_len: u64,
}

impl ChunkPlace {
    fn index_body(&self) -> Vec<u8> {
        let c = Chunk::parse(&self.body);
        let mut b = Vec::new();
        let (times, compression, compressed, uncompressed) = match &c {
            Some(c) => (
                [c.start_time, c.end_time],
                c.compression.clone(),
                c.records.len() as u64,
                c.uncompressed_size,
            ),
            None => ([0, 0], Vec::new(), 0, 0),
        };
        b.extend_from_slice(&times[0].to_le_bytes());
        b.extend_from_slice(&times[1].to_le_bytes());
        b.extend_from_slice(&self.start.to_le_bytes());
        b.extend_from_slice(&self.len.to_le_bytes());
        b.extend_from_slice(&((self.indexes.len() * 10) as u32).to_le_bytes());
        for (id, at) in &self.indexes {
            b.extend_from_slice(&id.to_le_bytes());
            b.extend_from_slice(&at.to_le_bytes());
        }
        b.extend_from_slice(&self.index_len.to_le_bytes());
        push_str(&mut b, &compression);
        b.extend_from_slice(&compressed.to_le_bytes());
        b.extend_from_slice(&uncompressed.to_le_bytes());
        b
    }
}

fn read_str(b: &[u8], at: usize) -> Option<Vec<u8>> {
    let n = u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?) as usize;
    Some(b.get(at + 4..at + 4 + n)?.to_vec())
}

fn push_str(b: &mut Vec<u8>, s: &[u8]) {
    b.extend_from_slice(&(s.len() as u32).to_le_bytes());
    b.extend_from_slice(s);
}

/// A Chunk record's body.
#[derive(Debug, Clone, PartialEq)]
pub struct Chunk {
    pub start_time: u64,
    pub end_time: u64,
    pub uncompressed_size: u64,
    pub crc: u32,
    pub compression: Vec<u8>,
    /// The (compressed) records.
    pub records: Vec<u8>,
}

/// Largest chunk contents the mutator decompresses.
const MAX_CHUNK: usize = 16 << 20;

impl Chunk {
    pub fn parse(b: &[u8]) -> Option<Chunk> {
        let u64_at = |at: usize| -> Option<u64> {
            Some(u64::from_le_bytes(b.get(at..at + 8)?.try_into().ok()?))
        };
        let compression = read_str(b, 28)?;
        let at = 32 + compression.len();
        let n = usize::try_from(u64_at(at)?).ok()?;
        Some(Chunk {
            start_time: u64_at(0)?,
            end_time: u64_at(8)?,
            uncompressed_size: u64_at(16)?,
            crc: u32::from_le_bytes(b.get(24..28)?.try_into().ok()?),
            compression,
            records: b.get(at + 8..at.checked_add(8 + n)?)?.to_vec(),
        })
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        let mut b = Vec::with_capacity(40 + self.records.len());
        b.extend_from_slice(&self.start_time.to_le_bytes());
        b.extend_from_slice(&self.end_time.to_le_bytes());
        b.extend_from_slice(&self.uncompressed_size.to_le_bytes());
        b.extend_from_slice(&self.crc.to_le_bytes());
        push_str(&mut b, &self.compression);
        b.extend_from_slice(&(self.records.len() as u64).to_le_bytes());
        b.extend_from_slice(&self.records);
        b
    }

    /// The records, decompressed (zstd or none).
    pub fn contents(&self) -> Option<Vec<u8>> {
        match self.compression.as_slice() {
            b"zstd" => zstd::stream::decode_all(self.records.as_slice())
                .ok()
                .filter(|raw| raw.len() <= MAX_CHUNK),
            b"" => Some(self.records.clone()),
            _ => None,
        }
    }

    /// Stores `raw` as the contents, compressed as declared, with a size
    /// and CRC that match.
    pub fn set_contents(&mut self, raw: &[u8], zstd_level: i32) {
        self.uncompressed_size = raw.len() as u64;
        self.crc = crc32fast::hash(raw);
        self.records = if self.compression == b"zstd" {
            zstd::bulk::compress(raw, zstd_level).expect("zstd compresses in memory")
        } else {
            raw.to_vec()
        };
    }
}

fn pick<'a, T>(v: &'a mut [T], rng: &mut FuzzRng) -> Option<&'a mut T> {
    if v.is_empty() {
        None
    } else {
        let i = rng.random_range(0..v.len());
        v.get_mut(i)
    }
}

/// Deletes, duplicates or swaps records.
fn shuffle_records(v: &mut Vec<Record>, rng: &mut FuzzRng) {
    if v.is_empty() {
        return;
    }
    let i = rng.random_range(0..v.len());
    let j = rng.random_range(0..v.len());
    match rng.random_range(0..3) {
        0 => {
            v.remove(i);
        }
        1 => {
            let r = v[i].clone();
            v.insert(j, r);
        }
        _ => v.swap(i, j),
    }
}

/// A broken length field: an interesting value or the true one nudged.
fn break_length(r: &mut Record, rng: &mut FuzzRng) {
    let n = r.body.len() as u64;
    r.len = Some(match rng.random_range(0..3) {
        0 => interesting(rng),
        1 => n.wrapping_add(rng.random_range(1..=16)),
        _ => n.wrapping_sub(rng.random_range(1..=16)),
    });
}

/// A field-level mutation of a record inside a chunk: for messages their
/// channel id, sequence, times or JSON data; else any byte edit.
fn mutate_inner(r: &mut Record, other: &[u8], rng: &mut FuzzRng) {
    if r.op == MESSAGE && r.body.len() >= 22 {
        let v = interesting(rng);
        match rng.random_range(0..6) {
            0 => r.body[0..2].copy_from_slice(&v.to_le_bytes()[..2]),
            1 => r.body[2..6].copy_from_slice(&v.to_le_bytes()[..4]),
            2 => r.body[6..14].copy_from_slice(&v.to_le_bytes()),
            3 => {
                let mut data = r.body.split_off(22);
                if !replace_number(&mut data, rng) {
                    mutate_bytes(&mut data, other, rng);
                }
                r.body.extend_from_slice(&data);
            }
            _ => {
                let mut data = r.body.split_off(22);
                havoc(&mut data, other, rng);
                r.body.extend_from_slice(&data);
            }
        }
    } else {
        havoc(&mut r.body, other, rng);
    }
}

/// Mutates the records inside a chunk, then recompresses it with a
/// matching size and CRC (almost always).
fn mutate_chunk(r: &mut Record, other: &[u8], rng: &mut FuzzRng) -> Option<()> {
    let mut c = Chunk::parse(&r.body)?;
    let mut raw = c.contents()?;
    match parse_records(&raw) {
        Some(mut inner) if !inner.is_empty() && rng.random_bool(0.9) => {
            for _ in 0..rng.random_range(1..=3) {
                match rng.random_range(0..8) {
                    0..=3 => mutate_inner(pick(&mut inner, rng)?, other, rng),
                    4 => shuffle_records(&mut inner, rng),
                    5 => break_length(pick(&mut inner, rng)?, rng),
                    6 => pick(&mut inner, rng)?.op = rng.random_range(0..=0x11),
                    _ => {
                        // a message from another place of the chunk
                        let i = rng.random_range(0..inner.len());
                        let j = rng.random_range(0..inner.len());
                        inner[i].body = inner[j].body.clone();
                    }
                }
            }
            raw.clear();
            write_records(&mut raw, &inner);
        }
        _ => havoc(&mut raw, other, rng),
    }
    if rng.random_bool(0.1) {
        c.compression = if c.compression.is_empty() {
            b"zstd".to_vec()
        } else {
            Vec::new()
        };
    }
    c.set_contents(&raw, 1);
    match rng.random_range(0..20) {
        0 => c.crc = rng.random(),
        1 => c.crc = 0,
        _ => {}
    }
    r.body = c.to_bytes();
    Some(())
}

/// A chunk header field set to an interesting value (declared size,
/// times, compression name).
fn mutate_chunk_header(r: &mut Record, rng: &mut FuzzRng) -> Option<()> {
    let mut c = Chunk::parse(&r.body)?;
    let v = interesting(rng);
    match rng.random_range(0..5) {
        0 | 1 => c.uncompressed_size = v,
        2 => c.start_time = v,
        3 => c.end_time = v,
        _ => {
            c.compression =
                [&b"lz4"[..], b"", b"zstd", b"ZSTD", b"\xff"][rng.random_range(0..5)].to_vec()
        }
    }
    r.body = c.to_bytes();
    Some(())
}

/// One structure-aware mutation of an MCAP file; `None` when `bytes` is
/// not a whole MCAP file (the caller falls back to byte mutations).
pub fn mutate(bytes: &[u8], other: &[u8], rng: &mut FuzzRng) -> Option<Vec<u8>> {
    let mut m = Mcap::parse(bytes)?;
    m.fix_indexes = rng.random_bool(0.9);
    m.fix_crcs = rng.random_bool(0.97);
    let chunks: Vec<usize> = (0..m.data.len())
        .filter(|&i| m.data[i].op == CHUNK)
        .collect();
    let in_summary = rng.random_bool(0.3);
    match rng.random_range(0..10) {
        0..=3 if !chunks.is_empty() => {
            let i = chunks[rng.random_range(0..chunks.len())];
            mutate_chunk(&mut m.data[i], other, rng)?;
        }
        4 if !chunks.is_empty() => {
            let i = chunks[rng.random_range(0..chunks.len())];
            mutate_chunk_header(&mut m.data[i], rng)?;
        }
        5 => {
            let v = if in_summary {
                &mut m.summary
            } else {
                &mut m.data
            };
            break_length(pick(v, rng)?, rng);
        }
        6 => {
            let v = if in_summary {
                &mut m.summary
            } else {
                &mut m.data
            };
            pick(v, rng)?.op = if rng.random_bool(0.8) {
                rng.random_range(0..=0x11)
            } else {
                rng.random()
            };
        }
        7 => shuffle_records(
            if in_summary {
                &mut m.summary
            } else {
                &mut m.data
            },
            rng,
        ),
        _ => {
            // a field within a record (schema, channel, metadata, index,
            // statistics): interesting integers land on string lengths,
            // ids and counts
            let v = if in_summary {
                &mut m.summary
            } else {
                &mut m.data
            };
            let r = pick(v, rng)?;
            if r.op == CHUNK && rng.random_bool(0.7) {
                mutate_chunk(r, other, rng)?;
            } else {
                havoc(&mut r.body, other, rng);
            }
        }
    }
    Some(m.to_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// The writer's own file comes back byte for byte: every fix-up
    /// (indexes, offsets, CRCs) computes what the writer wrote.
    #[test]
    fn rewrites_a_written_file_byte_for_byte() {
        let root = crate::targets::repo_root();
        for seed in crate::seeds::Seeds::load("mcap", &root).unwrap().small {
            let m = Mcap::parse(&seed).expect("a whole MCAP file");
            assert!(m.data_raw.is_none() && m.summary_raw.is_none());
            assert!(m.to_bytes() == seed);
            let chunk = m.data.iter().find(|r| r.op == CHUNK).unwrap();
            let c = Chunk::parse(&chunk.body).unwrap();
            let mut again = c.clone();
            again.set_contents(&c.contents().unwrap(), 1);
            assert_eq!(
                (again.crc, again.uncompressed_size),
                (c.crc, c.uncompressed_size)
            );
        }
    }

    /// Mutated files keep their CRCs and indexes right (most of them:
    /// some mutations break them on purpose): rewriting one with every
    /// fix-up changes nothing, so the mutations reach past the checks.
    #[test]
    fn mutated_files_are_consistent() {
        let root = crate::targets::repo_root();
        let seeds = crate::seeds::Seeds::load("mcap", &root).unwrap().small;
        let mut rng = FuzzRng::seed_from_u64(7);
        let mut consistent = 0;
        for k in 0..200 {
            let seed = &seeds[k % seeds.len()];
            let m = mutate(seed, seed, &mut rng).unwrap();
            if Mcap::parse(&m).is_some_and(|p| p.to_bytes() == m) {
                consistent += 1;
            }
        }
        assert!(consistent > 120, "{consistent} of 200");
    }
}
