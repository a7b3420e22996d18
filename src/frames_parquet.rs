//! A replay's frames as Parquet (through polars), for Python and polars
//! users: one row per 1 ms frame, a `frame` and a `time_s` column (the time
//! the frame's state is for, (frame + 1) ms: `replay::frame_time_s`), then one
//! Int32 column per state with its raw integers. Each column's Q format and
//! unit are in the file's key-value metadata (`drivebench.fields`, JSON), so
//! `raw / 2**q` gives the value.

use std::path::Path;

use polars::prelude::*;

use crate::golden::trace_file::{write_atomic, FieldHeader, TraceHeader};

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

/// Writes the frames to `file`, atomically.
pub fn write(file: &Path, header: &TraceHeader, values: &[i32]) -> Result<(), ParquetError> {
    let err = |message: String| ParquetError {
        file: file.display().to_string(),
        message,
    };
    let mut df = dataframe(header, values).map_err(|e| err(e.to_string()))?;
    let fields: Vec<&FieldHeader> = header.fields.iter().collect();
    let meta = serde_json::to_string(&fields).map_err(|e| err(e.to_string()))?;
    let mut bytes = Vec::new();
    ParquetWriter::new(&mut bytes)
        .with_key_value_metadata(Some(KeyValueMetadata::from_static(vec![
            ("drivebench.recording".to_string(), header.recording.clone()),
            ("drivebench.pipeline".to_string(), header.pipeline.clone()),
            ("drivebench.fields".to_string(), meta),
            (
                "drivebench.trace_hash".to_string(),
                header.trace_hash.clone(),
            ),
        ])))
        .finish(&mut df)
        .map_err(|e| err(e.to_string()))?;
    write_atomic(file, &bytes).map_err(|e| err(e.to_string()))
}
