//! A replay's frames as Parquet (through polars), for Python and polars
//! users: one row per 1 ms frame, a `frame` and a `time_s` column (the time
//! the frame's state is for, (frame + 1) ms: `replay::frame_time_s`), then one
//! Int32 column per state with its raw integers. Each column's unit, format
//! and Q (fraction bits) are in its Arrow field metadata (`unit`, `format`,
//! `q`: what `pyarrow.parquet.read_schema` shows) and, all together, in the
//! file's key-value metadata (`drivebench.fields`, JSON), so `raw / 2**q`
//! gives the value (`docs/replay-output.md`).

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use polars::prelude::*;
use polars_parquet::write::{
    row_group_iter, schema_to_metadata_key, FileWriter, KeyValue, Version, WriteOptions,
};

use crate::golden::trace_file::{FieldHeader, TraceHeader};
use crate::util::atomic_file::write_atomic;

/// Frames that could not be written.
#[derive(Debug, thiserror::Error)]
#[error("{file}: cannot write Parquet: {message}")]
pub struct ParquetError {
    pub file: String,
    pub message: String,
}

/// The frames as a polars DataFrame.
pub fn dataframe(header: &TraceHeader, values: &[i32]) -> PolarsResult<DataFrame> {
    let width = header.fields.len().max(1);
    let frames = values.len() / width;
    let mut columns: Vec<Column> = Vec::with_capacity(width + 2);
    columns.push(Column::new(
        "frame".into(),
        (0..frames as u32).collect::<Vec<u32>>(),
    ));
    columns.push(Column::new(
        "time_s".into(),
        (0..frames)
            .map(|k| crate::replay::frame_time_s(k, 1e-3))
            .collect::<Vec<f64>>(),
    ));
    for (j, f) in header.fields.iter().enumerate() {
        let col: Vec<i32> = values.iter().skip(j).step_by(width).copied().collect();
        columns.push(Column::new(f.name.as_str().into(), col));
    }
    DataFrame::new(frames, columns)
}

/// The Arrow schema of the frames: each state column carries `unit`,
/// `format` (`I14Q18`, `count`, `flag`) and, for IQ numbers, `q` (fraction
/// bits) in its field metadata, so `pyarrow.parquet.read_schema(...)` shows
/// them next to the column; `frame` and `time_s` say their units too.
fn schema_with_units(df: &DataFrame, header: &TraceHeader) -> ArrowSchema {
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
                    if let Some(h) = header.fields.iter().find(|h| h.name == name) {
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

/// Writes the frames to `file`, atomically. Written through polars'
/// Parquet writer (`polars-parquet`) rather than `ParquetWriter`, which
/// has no way to set per-field Arrow metadata.
pub fn write(file: &Path, header: &TraceHeader, values: &[i32]) -> Result<(), ParquetError> {
    let err = |message: String| ParquetError {
        file: file.display().to_string(),
        message,
    };
    let df = dataframe(header, values).map_err(|e| err(e.to_string()))?;
    let schema = schema_with_units(&df, header);
    let fields: Vec<&FieldHeader> = header.fields.iter().collect();
    let meta = serde_json::to_string(&fields).map_err(|e| err(e.to_string()))?;
    let options = WriteOptions {
        statistics: StatisticsOptions::default(),
        compression: ParquetCompression::default().into(),
        version: Version::V1,
        data_page_size: None,
    };
    let encodings = get_encodings(&schema);
    let mut bytes = Vec::new();
    let mut writer =
        FileWriter::try_new(&mut bytes, schema.clone(), options).map_err(|e| err(e.to_string()))?;
    let parquet_fields = writer.parquet_schema().fields().to_vec();
    for batch in df.iter_chunks(CompatLevel::newest(), false) {
        let rows = batch.len() as u64;
        if rows == 0 {
            continue;
        }
        let group = row_group_iter(batch, encodings.clone(), parquet_fields.clone(), options);
        writer.write(rows, group).map_err(|e| err(e.to_string()))?;
    }
    let kv = |key: &str, value: &str| KeyValue {
        key: key.to_string(),
        value: Some(value.to_string()),
    };
    writer
        .end(Some(vec![
            // the Arrow schema (with the field metadata) first, as polars does
            schema_to_metadata_key(&schema),
            kv("drivebench.recording", &header.recording),
            kv("drivebench.pipeline", &header.pipeline),
            kv("drivebench.fields", &meta),
            kv("drivebench.trace_hash", &header.trace_hash),
        ]))
        .map_err(|e| err(e.to_string()))?;
    write_atomic(file, &bytes).map_err(|e| err(e.to_string()))
}
