//! A replay's frames as Parquet (through polars), for Python and polars
//! users: one row per 1 ms frame, a `frame` and a `time_s` column (the time
//! the frame's state is for, (frame + 1) ms: `replay::frame_time_s`), then one
//! Int32 column per state with its raw integers. Each column's unit, format
//! and Q (fraction bits) are in its Arrow field metadata (`unit`, `format`,
//! `q`: what `pyarrow.parquet.read_schema` shows) and, all together, in the
//! file's key-value metadata (`drivebench.fields`, JSON), so `raw / 2**q`
//! gives the value (`docs/replay-output.md`).

use std::cell::Cell;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, BufWriter, Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use polars::prelude::*;
use polars_parquet::write::{
    row_group_iter, schema_to_metadata_key, to_parquet_schema, FileWriter, KeyValue, ParquetType,
    SchemaDescriptor, ThriftFileMetadata, Version, WriteOptions,
};
use polars_parquet_format::thrift::protocol::{
    TCompactInputProtocol, TCompactOutputProtocol, TFieldIdentifier, TListIdentifier,
    TOutputProtocol, TStructIdentifier, TType,
};
use polars_parquet_format::RowGroup;

use crate::golden::trace_file::{FieldHeader, TraceHeader};
use crate::util::atomic_file::Pending;

/// Frames that could not be written.
#[derive(Debug, thiserror::Error)]
#[error("{file}: cannot write Parquet: {message}")]
pub struct ParquetError {
    pub file: String,
    pub message: String,
}

/// Frames per row group: a streamed write holds one row group's rows
/// (about 10 MB for kf5-rls), whatever the drive's length.
pub const ROW_GROUP_FRAMES: usize = 1 << 16;

/// The frames as a polars DataFrame.
pub fn dataframe(header: &TraceHeader, values: &[i32]) -> PolarsResult<DataFrame> {
    dataframe_from(&header.fields, 0, values)
}

/// The frames `values` (row-major rows of `fields`) as a polars DataFrame
/// whose first frame is `first`.
fn dataframe_from(fields: &[FieldHeader], first: usize, values: &[i32]) -> PolarsResult<DataFrame> {
    let width = fields.len().max(1);
    let frames = values.len() / width;
    let mut columns: Vec<Column> = Vec::with_capacity(width + 2);
    let ks = first..first + frames;
    columns.push(Column::new(
        "frame".into(),
        ks.clone().map(|k| k as u32).collect::<Vec<u32>>(),
    ));
    columns.push(Column::new(
        "time_s".into(),
        ks.map(|k| crate::replay::frame_time_s(k, 1e-3))
            .collect::<Vec<f64>>(),
    ));
    for (j, f) in fields.iter().enumerate() {
        let col: Vec<i32> = values.iter().skip(j).step_by(width).copied().collect();
        columns.push(Column::new(f.name.as_str().into(), col));
    }
    DataFrame::new(frames, columns)
}

/// The Arrow schema of the frames: each state column carries `unit`,
/// `format` (`I14Q18`, `count`, `flag`) and, for IQ numbers, `q` (fraction
/// bits) in its field metadata, so `pyarrow.parquet.read_schema(...)` shows
/// them next to the column; `frame` and `time_s` say their units too.
fn schema_with_units(df: &DataFrame, fields: &[FieldHeader]) -> ArrowSchema {
    let plain = df.schema().to_arrow(CompatLevel::newest());
    plain
        .iter_values()
        .cloned()
        .map(|mut field| {
            let mut meta: BTreeMap<PlSmallStr, PlSmallStr> = BTreeMap::new();
            match field.name.as_str() {
                "frame" => {
                    meta.insert("unit".into(), "frame (1 ms)".into());
                }
                "time_s" => {
                    meta.insert("unit".into(), "s".into());
                }
                name => {
                    if let Some(h) = fields.iter().find(|h| h.name == name) {
                        meta.insert("unit".into(), h.unit.as_str().into());
                        meta.insert("format".into(), h.format.as_str().into());
                        if let Some(q) = h.q() {
                            meta.insert("q".into(), q.to_string().into());
                        }
                    }
                }
            }
            field.metadata = Some(Arc::new(meta));
            field
        })
        .collect()
}

/// Writes the frames to `file`, atomically ([`FramesWriter`] given the
/// whole trace).
pub fn write(file: &Path, header: &TraceHeader, values: &[i32]) -> Result<(), ParquetError> {
    let mut w = FramesWriter::new(file, &header.fields)?;
    w.rows(values)?;
    w.finish(header)
}

/// Frames written to Parquet as a replay makes them: one row group per
/// [`ROW_GROUP_FRAMES`] frames, into a temporary file renamed over the
/// target by [`FramesWriter::finish`] (dropped before, nothing is left).
/// Written through polars' Parquet writer (`polars-parquet`) rather than
/// `ParquetWriter`, which has no way to set per-field Arrow metadata; the
/// schema and the key-value metadata are those of the whole trace, the
/// trace hash (known at the end) in the footer.
///
/// Memory does not grow with the drive: polars' `FileWriter` keeps every
/// row group's metadata and every page's header and statistics until its
/// footer (about 3 KB per column chunk: 54 columns × 220 row groups, 39 MB,
/// at 4 h). Here each row group is written by a `FileWriter` of its own,
/// straight into the file, and its metadata, moved to the row group's place
/// in the file, is spilled (Thrift compact, to an unnamed temporary file,
/// [`crate::util::spill::unnamed_file`]); the footer is polars' footer of
/// no row group with the spilled row groups streamed into it one at a
/// time. The file holds what polars' writer writes of the same row groups
/// (pages, chunk statistics, schema, key-value metadata) but no page index:
/// with one page per column chunk (a chunk is 256 KB of `Int32`, under the
/// page size) a page's column and offset index say what the chunk's
/// statistics and offset say already.
pub struct FramesWriter {
    file: PathBuf,
    fields: Vec<FieldHeader>,
    schema: ArrowSchema,
    parquet_schema: SchemaDescriptor,
    options: WriteOptions,
    parquet_fields: Vec<ParquetType>,
    /// polars' footer of the file without row groups: the Parquet schema,
    /// version, writer and column orders every footer has.
    template: ThriftFileMetadata,
    out: BufWriter<File>,
    /// Bytes in `out` so far.
    offset: u64,
    /// Each row group's metadata, Thrift compact, in file order.
    groups: BufWriter<File>,
    /// The row group being written, as its `FileWriter` wrote it (reused:
    /// one row group's compressed pages).
    pages: Vec<u8>,
    /// Row groups written.
    group_count: usize,
    pending: Pending,
    /// Frames per row group.
    group_frames: usize,
    /// Rows not yet in a row group, row-major.
    rows: Vec<i32>,
    /// Frames written in row groups so far.
    written: usize,
}

impl std::fmt::Debug for FramesWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FramesWriter")
            .field("file", &self.file)
            .field("written", &self.written)
            .field("row_groups", &self.group_count)
            .finish_non_exhaustive()
    }
}

/// Parquet's magic, at both ends of the file.
const MAGIC: &[u8; 4] = b"PAR1";

/// What a row group's `FileWriter` writes: its bytes past its own magic
/// while `passing` (its row group), none after (its page index and footer).
struct Tap<'a> {
    out: &'a mut Vec<u8>,
    passing: &'a Cell<bool>,
    /// Bytes still to skip (the one-group file's magic).
    skip: usize,
}

impl Write for Tap<'_> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if self.passing.get() {
            let skip = self.skip.min(buf.len());
            self.skip -= skip;
            self.out.extend_from_slice(&buf[skip..]);
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Moves column chunk `c` (its offsets the one-group file's) `by` bytes,
/// without a page index.
fn move_chunk(c: &mut polars_parquet_format::ColumnChunk, by: i64) {
    c.file_offset += by;
    c.offset_index_offset = None;
    c.offset_index_length = None;
    c.column_index_offset = None;
    c.column_index_length = None;
    if let Some(m) = &mut c.meta_data {
        m.data_page_offset += by;
        m.dictionary_page_offset = m.dictionary_page_offset.map(|o| o + by);
        m.index_page_offset = m.index_page_offset.map(|o| o + by);
    }
}

impl FramesWriter {
    /// A writer of frames of `fields` into `file`.
    pub fn new(file: &Path, fields: &[FieldHeader]) -> Result<FramesWriter, ParquetError> {
        FramesWriter::with_row_groups_of(file, fields, ROW_GROUP_FRAMES)
    }

    /// [`FramesWriter::new`] with `frames` frames per row group.
    fn with_row_groups_of(
        file: &Path,
        fields: &[FieldHeader],
        frames: usize,
    ) -> Result<FramesWriter, ParquetError> {
        let err = |e: &dyn std::fmt::Display| error(file, e);
        let empty = dataframe_from(fields, 0, &[]).map_err(|e| err(&e))?;
        let schema = schema_with_units(&empty, fields);
        let options = WriteOptions {
            statistics: StatisticsOptions::default(),
            compression: ParquetCompression::default().into(),
            version: Version::V1,
            data_page_size: None,
        };
        let parquet_schema = to_parquet_schema(&schema).map_err(|e| err(&e))?;
        let mut none = FileWriter::new_with_parquet_schema(
            std::io::sink(),
            schema.clone(),
            parquet_schema.clone(),
            options,
        );
        none.end(None).map_err(|e| err(&e))?;
        let (_, template) = none.into_inner_and_metadata();
        let parquet_fields = parquet_schema.fields().to_vec();
        let mut pending = Pending::create(file).map_err(|e| err(&e))?;
        let out = pending.file().try_clone().map_err(|e| err(&e))?;
        let mut out = BufWriter::with_capacity(1 << 20, out);
        out.write_all(MAGIC).map_err(|e| err(&e))?;
        let dir = file.parent().unwrap_or(Path::new("."));
        let groups = crate::util::spill::unnamed_file(dir).map_err(|e| err(&e))?;
        Ok(FramesWriter {
            file: file.to_path_buf(),
            fields: fields.to_vec(),
            schema,
            parquet_schema,
            options,
            parquet_fields,
            template,
            out,
            offset: MAGIC.len() as u64,
            groups: BufWriter::with_capacity(1 << 16, groups),
            pages: Vec::new(),
            group_count: 0,
            pending,
            group_frames: frames.max(1),
            rows: Vec::new(),
            written: 0,
        })
    }

    /// The next rows, row-major.
    pub fn rows(&mut self, rows: &[i32]) -> Result<(), ParquetError> {
        let group = self.fields.len().max(1) * self.group_frames;
        let mut rest = rows;
        while !rest.is_empty() {
            let room = group - self.rows.len();
            let (now, later) = rest.split_at(room.min(rest.len()));
            self.rows.extend_from_slice(now);
            rest = later;
            if self.rows.len() == group {
                self.row_group()?;
            }
        }
        Ok(())
    }

    /// Bytes the writer holds of the frames it was given: the rows of the
    /// row group not yet written (each written row group's metadata is in
    /// the spill), whatever the number of frames written before.
    pub fn held(&self) -> usize {
        self.rows.capacity() * std::mem::size_of::<i32>() + self.pages.capacity()
    }

    /// The rows held written as a row group (none when none is held), by a
    /// `FileWriter` of its own into [`FramesWriter::pages`], then copied
    /// into the file column chunk by column chunk, each followed by its
    /// metadata at its place in the file (what polars' writer writes after
    /// each chunk), and the row group's metadata spilled.
    fn row_group(&mut self) -> Result<(), ParquetError> {
        let err = |e: &dyn std::fmt::Display| error(&self.file, e);
        if self.rows.is_empty() {
            return Ok(());
        }
        let df = dataframe_from(&self.fields, self.written, &self.rows).map_err(|e| err(&e))?;
        let passing = Cell::new(true);
        self.pages.clear();
        let tap = Tap {
            out: &mut self.pages,
            passing: &passing,
            skip: MAGIC.len(),
        };
        let mut one = FileWriter::new_with_parquet_schema(
            tap,
            self.schema.clone(),
            self.parquet_schema.clone(),
            self.options,
        );
        for batch in df.iter_chunks(CompatLevel::newest(), false) {
            let rows = batch.len() as u64;
            if rows == 0 {
                continue;
            }
            let group = row_group_iter(
                batch,
                get_encodings(&self.schema),
                self.parquet_fields.clone(),
                self.options,
            );
            one.write(rows, group).map_err(|e| err(&e))?;
        }
        // its page index and footer are not the file's
        passing.set(false);
        one.end(None).map_err(|e| err(&e))?;
        let (_, meta) = one.into_inner_and_metadata();
        for mut g in meta.row_groups {
            let mut first = None;
            for c in &mut g.columns {
                let m = c
                    .meta_data
                    .as_ref()
                    .ok_or_else(|| err(&"a column chunk without metadata"))?;
                let start = m.dictionary_page_offset.unwrap_or(m.data_page_offset);
                let outside = || err(&"a column chunk outside its row group");
                let at = usize::try_from(start)
                    .ok()
                    .and_then(|s| s.checked_sub(MAGIC.len()));
                let len = usize::try_from(m.total_compressed_size).map_err(|_| outside())?;
                let pages = at
                    .and_then(|at| self.pages.get(at..at.checked_add(len)?))
                    .ok_or_else(outside)?;
                self.out.write_all(pages).map_err(|e| err(&e))?;
                let by = self.offset as i64 - start;
                first.get_or_insert(by);
                move_chunk(c, by);
                self.offset += len as u64;
                let m = c.meta_data.as_ref().expect("checked above");
                let n = m
                    .write_to_out_protocol(&mut TCompactOutputProtocol::new(&mut self.out))
                    .map_err(|e| err(&e))?;
                self.offset += n as u64;
            }
            g.file_offset = g.file_offset.map(|o| o + first.unwrap_or(0));
            g.ordinal = self.group_count.try_into().ok();
            g.write_to_out_protocol(&mut TCompactOutputProtocol::new(&mut self.groups))
                .map_err(|e| err(&e))?;
            self.group_count += 1;
        }
        self.written += df.height();
        self.rows.clear();
        Ok(())
    }

    /// The last row group and the footer written, with `header`'s metadata
    /// (its fields must be the writer's), and the file renamed into place.
    pub fn finish(mut self, header: &TraceHeader) -> Result<(), ParquetError> {
        self.row_group()?;
        let file = self.file.clone();
        let err = |e: &dyn std::fmt::Display| error(&file, e);
        let fields: Vec<&FieldHeader> = header.fields.iter().collect();
        let meta = serde_json::to_string(&fields).map_err(|e| err(&e))?;
        let kv = |key: &str, value: &str| KeyValue {
            key: key.to_string(),
            value: Some(value.to_string()),
        };
        let kv = vec![
            // the Arrow schema (with the field metadata) first, as polars does
            schema_to_metadata_key(&self.schema),
            kv("drivebench.recording", &header.recording),
            kv("drivebench.pipeline", &header.pipeline),
            kv("drivebench.fields", &meta),
            kv("drivebench.trace_hash", &header.trace_hash),
        ];
        let mut groups = self.groups.into_inner().map_err(|e| err(&e.into_error()))?;
        groups.rewind().map_err(|e| err(&e))?;
        let mut out = self.out;
        let len = footer(
            &mut out,
            &self.template,
            self.written as i64,
            (
                self.group_count,
                &mut BufReader::with_capacity(1 << 16, groups),
            ),
            kv,
        )
        .map_err(|e| err(&e))?;
        out.write_all(&len.to_le_bytes()).map_err(|e| err(&e))?;
        out.write_all(MAGIC).map_err(|e| err(&e))?;
        out.into_inner()
            .map_err(|e| err(&e.into_error()))?
            .flush()
            .map_err(|e| err(&e))?;
        self.pending.commit().map_err(|e| err(&e))
    }
}

/// Writes the file's metadata (Thrift compact, field by field as
/// `FileMetaData::write_to_out_protocol` does) to `out`: `template`'s
/// schema, version, writer and column orders, `rows` rows, the `groups.0`
/// row groups read one at a time from `groups.1`, and `kv`. Gives its
/// length.
fn footer(
    out: &mut impl Write,
    template: &ThriftFileMetadata,
    rows: i64,
    groups: (usize, &mut impl std::io::Read),
    kv: Vec<KeyValue>,
) -> polars_parquet_format::thrift::Result<i32> {
    let list = |n: usize| TListIdentifier::new(TType::Struct, n as u32);
    let mut o = TCompactOutputProtocol::new(out);
    let mut n = o.write_struct_begin(&TStructIdentifier::new("FileMetaData"))?;
    n += o.write_field_begin(&TFieldIdentifier::new("version", TType::I32, 1))?;
    n += o.write_i32(template.version)?;
    n += o.write_field_end()?;
    n += o.write_field_begin(&TFieldIdentifier::new("schema", TType::List, 2))?;
    n += o.write_list_begin(&list(template.schema.len()))?;
    for e in &template.schema {
        n += e.write_to_out_protocol(&mut o)?;
    }
    n += o.write_list_end()?;
    n += o.write_field_end()?;
    n += o.write_field_begin(&TFieldIdentifier::new("num_rows", TType::I64, 3))?;
    n += o.write_i64(rows)?;
    n += o.write_field_end()?;
    n += o.write_field_begin(&TFieldIdentifier::new("row_groups", TType::List, 4))?;
    n += o.write_list_begin(&list(groups.0))?;
    for _ in 0..groups.0 {
        let g = RowGroup::read_from_in_protocol(&mut TCompactInputProtocol::new(
            &mut *groups.1,
            usize::MAX,
        ))?;
        n += g.write_to_out_protocol(&mut o)?;
    }
    n += o.write_list_end()?;
    n += o.write_field_end()?;
    n += o.write_field_begin(&TFieldIdentifier::new("key_value_metadata", TType::List, 5))?;
    n += o.write_list_begin(&list(kv.len()))?;
    for e in &kv {
        n += e.write_to_out_protocol(&mut o)?;
    }
    n += o.write_list_end()?;
    n += o.write_field_end()?;
    if let Some(by) = &template.created_by {
        n += o.write_field_begin(&TFieldIdentifier::new("created_by", TType::String, 6))?;
        n += o.write_string(by)?;
        n += o.write_field_end()?;
    }
    if let Some(orders) = &template.column_orders {
        n += o.write_field_begin(&TFieldIdentifier::new("column_orders", TType::List, 7))?;
        n += o.write_list_begin(&list(orders.len()))?;
        for e in orders {
            n += e.write_to_out_protocol(&mut o)?;
        }
        n += o.write_list_end()?;
        n += o.write_field_end()?;
    }
    n += o.write_field_stop()?;
    n += o.write_struct_end()?;
    Ok(n as i32)
}

fn error(file: &Path, e: &dyn std::fmt::Display) -> ParquetError {
    ParquetError {
        file: file.display().to_string(),
        message: e.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::golden::trace_file::TRACE_SCHEMA;

    fn header(frames: usize) -> TraceHeader {
        let field = |name: &str, format: &str| FieldHeader {
            name: name.into(),
            unit: "rpm".into(),
            format: format.into(),
        };
        TraceHeader {
            schema: TRACE_SCHEMA,
            recording: "r".into(),
            recording_hash: "h".into(),
            pipeline: "kf5".into(),
            frames: frames as u64,
            fields: vec![field("omega_m", "I14Q18"), field("n", "count")],
            trace_hash: "t".into(),
            calibration_hash: "c".into(),
            events: 0,
            made_from: None,
        }
    }

    fn read_back(file: &Path) -> (DataFrame, ArrowSchema, Vec<KeyValue>, usize) {
        let mut f = std::fs::File::open(file).unwrap();
        let meta = polars_parquet::read::read_metadata(&mut f).unwrap();
        let kv = meta.key_value_metadata().clone().unwrap();
        let groups = meta.row_groups.len();
        let mut reader = ParquetReader::new(std::fs::File::open(file).unwrap());
        let schema = reader.schema().unwrap();
        let arrow: ArrowSchema = schema.iter_values().cloned().collect();
        (reader.finish().unwrap(), arrow, kv, groups)
    }

    /// The file's footer, decoded.
    fn footer_of(bytes: &[u8]) -> (ThriftFileMetadata, usize) {
        let n = bytes.len();
        let len = i32::from_le_bytes(bytes[n - 8..n - 4].try_into().unwrap()) as usize;
        let mut at = &bytes[n - 8 - len..n - 8];
        let meta = ThriftFileMetadata::read_from_in_protocol(&mut TCompactInputProtocol::new(
            &mut at,
            usize::MAX,
        ))
        .unwrap();
        (meta, n - 8 - len)
    }

    /// What polars' own `FileWriter` writes of the same row groups (what
    /// `FramesWriter` wrote before it spilled their metadata).
    fn polars_own(file: &Path, h: &TraceHeader, values: &[i32], group_frames: usize) {
        let w = FramesWriter::with_row_groups_of(file, &h.fields, group_frames).unwrap();
        let out = std::io::BufWriter::new(std::fs::File::create(file).unwrap());
        let mut fw = FileWriter::try_new(out, w.schema.clone(), w.options).unwrap();
        let width = h.fields.len();
        for (k, rows) in values.chunks(width * group_frames).enumerate() {
            let df = dataframe_from(&h.fields, k * group_frames, rows).unwrap();
            for batch in df.iter_chunks(CompatLevel::newest(), false) {
                let n = batch.len() as u64;
                let g = row_group_iter(
                    batch,
                    get_encodings(&w.schema),
                    w.parquet_fields.clone(),
                    w.options,
                );
                fw.write(n, g).unwrap();
            }
        }
        let kv = |key: &str, value: String| KeyValue {
            key: key.into(),
            value: Some(value),
        };
        let fields: Vec<&FieldHeader> = h.fields.iter().collect();
        fw.end(Some(vec![
            schema_to_metadata_key(&w.schema),
            kv("drivebench.recording", h.recording.clone()),
            kv("drivebench.pipeline", h.pipeline.clone()),
            kv("drivebench.fields", serde_json::to_string(&fields).unwrap()),
            kv("drivebench.trace_hash", h.trace_hash.clone()),
        ]))
        .unwrap();
        fw.into_inner().flush().unwrap();
    }

    /// Hundreds of row groups: the writer holds one row group's rows
    /// whatever the number written before (their metadata is spilled), and
    /// the file is polars' own of the same row groups: the same page bytes,
    /// the same footer but for the page index it does not write, read back
    /// as the same frames.
    #[test]
    fn many_row_groups_hold_one_row_groups_rows_and_are_polars_own_file() {
        let dir = std::env::temp_dir().join(format!("frames_parquet_many_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (group, groups) = (64, 150);
        let frames = group * groups + 17;
        let h = header(frames);
        let values: Vec<i32> = (0..2 * frames as i32)
            .map(|v| v.wrapping_mul(40_503) >> 7)
            .collect();
        let (ours, theirs) = (dir.join("ours.parquet"), dir.join("theirs.parquet"));
        let mut w = FramesWriter::with_row_groups_of(&ours, &h.fields, group).unwrap();
        let mut held = Vec::new();
        for (k, rows) in values.chunks(2 * 100).enumerate() {
            w.rows(rows).unwrap();
            if k >= 3 {
                held.push(w.held());
            }
        }
        assert_eq!(w.group_count, groups);
        // the rows of one row group and its pages, however many were written
        assert!(held.iter().all(|&b| b == held[0]), "{held:?}");
        assert!(held[0] < 2 * group * 4 + 4096, "{held:?}");
        w.finish(&h).unwrap();
        polars_own(&theirs, &h, &values, group);
        let (a, b) = (
            std::fs::read(&ours).unwrap(),
            std::fs::read(&theirs).unwrap(),
        );
        let ((mine, data), (mut own, _)) = (footer_of(&a), footer_of(&b));
        assert_eq!(mine.row_groups.len(), groups + 1);
        let differ = a[..data].iter().zip(&b[..data]).position(|(x, y)| x != y);
        assert_eq!(differ, None, "the magic and the pages ({data} bytes)");
        for g in &mut own.row_groups {
            for c in &mut g.columns {
                c.offset_index_offset = None;
                c.offset_index_length = None;
                c.column_index_offset = None;
                c.column_index_length = None;
            }
        }
        assert_eq!(mine, own);
        let (x, y) = (read_back(&ours), read_back(&theirs));
        assert!(x.0.equals(&dataframe(&h, &values).unwrap()));
        assert!(x.0.equals(&y.0));
        assert_eq!((x.1, x.2, x.3), (y.1, y.2, y.3));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Frames written a block at a time are the frames written whole: the
    /// same DataFrame (the trace's), the same schema with the field
    /// metadata, the same key-value metadata; one row group per
    /// [`ROW_GROUP_FRAMES`] frames, and nothing left beside the file.
    #[test]
    fn frames_written_in_blocks_are_the_frames_written_whole() {
        let dir = std::env::temp_dir().join(format!("frames_parquet_{}", std::process::id()));
        let frames = 2 * ROW_GROUP_FRAMES + 12_345;
        let h = header(frames);
        let values: Vec<i32> = (0..2 * frames as i32)
            .map(|v| v.wrapping_mul(2_654_435))
            .collect();
        let (whole, blocks) = (dir.join("whole.parquet"), dir.join("blocks.parquet"));
        write(&whole, &h, &values).unwrap();
        let mut w = FramesWriter::new(&blocks, &h.fields).unwrap();
        for rows in values.chunks(2 * 2048) {
            w.rows(rows).unwrap();
        }
        w.finish(&h).unwrap();
        let (a, b) = (read_back(&whole), read_back(&blocks));
        assert!(a.0.equals(&dataframe(&h, &values).unwrap()));
        assert!(b.0.equals(&a.0));
        assert_eq!(b.1, a.1);
        assert_eq!(b.2, a.2);
        assert_eq!((a.3, b.3), (3, 3));
        let omega = b.1.get("omega_m").unwrap().metadata.clone().unwrap();
        assert_eq!(omega.get("q").map(|q| q.as_str()), Some("18"));
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        assert_eq!(names.len(), 2, "{names:?}");
        // dropped unfinished: nothing written, nothing left
        let mut w = FramesWriter::new(&dir.join("half.parquet"), &h.fields).unwrap();
        w.rows(&values).unwrap();
        drop(w);
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 2);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
