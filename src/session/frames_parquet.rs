//! A replay's frames as Parquet (through polars), for Python and polars
//! users: one row per 1 ms frame, a `frame` and a `time_s` column (the time
//! the frame's state is for, (frame + 1) ms: `replay::frame_time_s`), then one
//! Int32 column per state with its raw integers. Each column's unit, format
//! and Q (fraction bits) are in its Arrow field metadata (`unit`, `format`,
//! `q`: what `pyarrow.parquet.read_schema` shows) and, all together, in the
//! file's key-value metadata (`drivebench.fields`, JSON), so `raw / 2**q`
//! gives the value (`docs/replay-output.md`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use polars::prelude::*;
use polars_parquet::write::{
    row_group_iter, schema_to_metadata_key, FileWriter, KeyValue, ParquetType, Version,
    WriteOptions,
};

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
pub struct FramesWriter {
    file: PathBuf,
    fields: Vec<FieldHeader>,
    schema: ArrowSchema,
    options: WriteOptions,
    parquet_fields: Vec<ParquetType>,
    writer: FileWriter<std::io::BufWriter<std::fs::File>>,
    pending: Pending,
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
            .finish_non_exhaustive()
    }
}

impl FramesWriter {
    /// A writer of frames of `fields` into `file`.
    pub fn new(file: &Path, fields: &[FieldHeader]) -> Result<FramesWriter, ParquetError> {
        let err = |e: &dyn std::fmt::Display| error(file, e);
        let empty = dataframe_from(fields, 0, &[]).map_err(|e| err(&e))?;
        let schema = schema_with_units(&empty, fields);
        let options = WriteOptions {
            statistics: StatisticsOptions::default(),
            compression: ParquetCompression::default().into(),
            version: Version::V1,
            data_page_size: None,
        };
        let mut pending = Pending::create(file).map_err(|e| err(&e))?;
        let out = pending.file().try_clone().map_err(|e| err(&e))?;
        let writer = FileWriter::try_new(
            std::io::BufWriter::with_capacity(1 << 20, out),
            schema.clone(),
            options,
        )
        .map_err(|e| err(&e))?;
        let parquet_fields = writer.parquet_schema().fields().to_vec();
        Ok(FramesWriter {
            file: file.to_path_buf(),
            fields: fields.to_vec(),
            schema,
            options,
            parquet_fields,
            writer,
            pending,
            rows: Vec::new(),
            written: 0,
        })
    }

    /// The next rows, row-major.
    pub fn rows(&mut self, rows: &[i32]) -> Result<(), ParquetError> {
        let group = self.fields.len().max(1) * ROW_GROUP_FRAMES;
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

    /// The rows held written as a row group (none when none is held).
    fn row_group(&mut self) -> Result<(), ParquetError> {
        let err = |e: &dyn std::fmt::Display| error(&self.file, e);
        if self.rows.is_empty() {
            return Ok(());
        }
        let df = dataframe_from(&self.fields, self.written, &self.rows).map_err(|e| err(&e))?;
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
            self.writer.write(rows, group).map_err(|e| err(&e))?;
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
        self.writer
            .end(Some(vec![
                // the Arrow schema (with the field metadata) first, as polars does
                schema_to_metadata_key(&self.schema),
                kv("drivebench.recording", &header.recording),
                kv("drivebench.pipeline", &header.pipeline),
                kv("drivebench.fields", &meta),
                kv("drivebench.trace_hash", &header.trace_hash),
            ]))
            .map_err(|e| err(&e))?;
        use std::io::Write as _;
        self.writer
            .into_inner()
            .into_inner()
            .map_err(|e| err(&e.into_error()))?
            .flush()
            .map_err(|e| err(&e))?;
        self.pending.commit().map_err(|e| err(&e))
    }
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
