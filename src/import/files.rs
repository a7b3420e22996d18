//! A log imported from its files (`drivebench import`, `add --mapping`):
//! the log read a record at a time in passes, the recording streamed into
//! a temporary file beside the output ([`Pending`]), read back by the strict
//! reader a chunk at a time and compared, row by row through a hash per
//! channel, with what was written, and only then put in place. Nothing is
//! written on an error; memory does not grow with the log.

use std::cell::RefCell;
use std::io::Write;
use std::path::Path;

use crate::import::{import_into, ImportError, Report, Source};
use crate::recording::mapped::Mapped;
use crate::recording::{Channel, RecordingError, Rows, StreamEncoder};
use crate::util::atomic_file::Pending;
use crate::util::error_text::error_chain;
use crate::util::fnv::Xxh3;

fn read(p: &Path) -> Result<Vec<u8>, String> {
    std::fs::read(p).map_err(|e| format!("{}: {e}", p.display()))
}

fn read_text(p: &Path) -> Result<String, String> {
    String::from_utf8(read(p)?).map_err(|_| format!("{}: not UTF-8 text", p.display()))
}

/// A hash per channel of its rows (time and values; -0 as 0, as the
/// recording compares them), fed as they are written and as they are read.
struct RowHashes(Vec<(usize, Xxh3)>);

impl RowHashes {
    fn new(n: usize) -> Self {
        RowHashes((0..n).map(|_| (0, Xxh3::new())).collect())
    }
    fn row(&mut self, k: usize, t: i64, row: &[f64]) {
        let (n, h) = &mut self.0[k];
        *n += 1;
        h.write_bytes(&t.to_le_bytes());
        for &v in row {
            let v = if v == 0.0 { 0.0f64 } else { v };
            h.write_bytes(&v.to_bits().to_le_bytes());
        }
    }
    fn values(&self) -> Vec<(usize, u64)> {
        self.0.iter().map(|(n, h)| (*n, h.value())).collect()
    }
}

/// The file being written: the encoder, the temporary file and the hashes
/// of what went in.
struct Writing {
    encoder: StreamEncoder,
    file: std::io::BufWriter<std::fs::File>,
    pending: Pending,
    templates: Vec<Channel>,
    hashes: RowHashes,
}

/// Imports a log into the recording `out`, streamed (`label` names it in
/// the reader's errors); gives the report. On any error nothing is
/// written.
pub fn import_to(
    log: &Path,
    mapping: &Path,
    dbc: Option<&Path>,
    out: &Path,
    label: &Path,
) -> Result<Report, String> {
    // the log readable, as reading it whole would have found
    std::fs::File::open(log)
        .and_then(|mut f| std::io::Read::read(&mut f, &mut [0u8; 1]))
        .map_err(|e| format!("{}: {e}", log.display()))?;
    let mapping_text = read_text(mapping)?;
    let dbc_text = dbc.map(read_text).transpose()?;
    let log_name = log.display().to_string();
    let mapping_name = mapping.display().to_string();
    let dbc_name = dbc.map(|d| d.display().to_string());
    let open = || {
        let f = std::fs::File::open(log)?;
        Ok(Box::new(std::io::BufReader::with_capacity(1 << 20, f)) as Box<dyn std::io::Read>)
    };
    let cannot_write = |e: std::io::Error| RecordingError {
        file: out.to_path_buf(),
        channel: None,
        time_ns: None,
        message: format!("cannot write: {e}"),
    };
    let writing: RefCell<Option<Writing>> = RefCell::new(None);
    let failed: RefCell<Option<RecordingError>> = RefCell::new(None);
    let mut sink = |block: &[Channel]| -> Result<(), ImportError> {
        let r = (|| {
            let mut w = writing.borrow_mut();
            if w.is_none() {
                let encoder = StreamEncoder::new(block, label)?;
                let mut pending = Pending::create(out).map_err(cannot_write)?;
                let f = pending.file().try_clone().map_err(cannot_write)?;
                *w = Some(Writing {
                    encoder,
                    file: std::io::BufWriter::with_capacity(1 << 20, f),
                    pending,
                    templates: block
                        .iter()
                        .map(|c| Channel {
                            times_ns: Vec::new(),
                            values: Vec::new(),
                            ..c.clone()
                        })
                        .collect(),
                    hashes: RowHashes::new(block.len()),
                });
            }
            let w = w.as_mut().expect("made above");
            for (k, c) in block.iter().enumerate() {
                for i in 0..c.len() {
                    w.hashes.row(k, c.times_ns[i], c.row(i));
                }
            }
            let rows: Vec<Rows> = block
                .iter()
                .map(|c| Rows {
                    times_ns: &c.times_ns,
                    values: &c.values,
                })
                .collect();
            w.encoder.rows(&rows)?;
            let bytes = w.encoder.take_written();
            w.file.write_all(&bytes).map_err(cannot_write)
        })();
        r.map_err(|e| {
            *failed.borrow_mut() = Some(e);
            ImportError::new(&log_name, "the recording could not be written")
        })
    };
    let result = import_into(
        &Source {
            log_name: &log_name,
            open: &open,
            mapping_name: &mapping_name,
            mapping_text: &mapping_text,
            dbc: dbc_name.as_deref().zip(dbc_text.as_deref()),
        },
        &mut sink,
    );
    if let Some(e) = failed.into_inner() {
        return Err(error_chain(&e));
    }
    let (report, metadata) = result.map_err(|e| error_chain(&e))?;
    let Writing {
        encoder,
        mut file,
        pending,
        templates,
        hashes,
    } = writing.into_inner().expect("an import writes rows");
    let rest = encoder.finish(&metadata);
    file.write_all(&rest)
        .and_then(|()| file.flush())
        .map_err(|e| error_chain(&cannot_write(e)))?;
    drop(file);
    // the strict reader must take what we wrote, and give it back
    let mapped = Mapped::open(pending.path()).map_err(|e| error_chain(&cannot_write(e)))?;
    let release = |a, b| mapped.release(a, b);
    let back: RefCell<Option<(Vec<Option<usize>>, RowHashes)>> = RefCell::new(None);
    let back_meta = crate::recording::read_rows(mapped.bytes(), &release, label, |declared| {
        // each declared channel's place among those written (by topic)
        let same = |d: &Channel, c: &Channel| {
            d.topic == c.topic && d.period_ns == c.period_ns && d.fields == c.fields
        };
        let index: Vec<Option<usize>> = declared
            .iter()
            .map(|d| templates.iter().position(|c| same(d, c)))
            .collect();
        let ok = declared.len() == templates.len() && index.iter().all(Option::is_some);
        *back.borrow_mut() = ok.then(|| (index, RowHashes::new(templates.len())));
        |k: usize, t: i64, row: &[f64]| {
            if let Some((index, h)) = back.borrow_mut().as_mut() {
                if let Some(j) = index[k] {
                    h.row(j, t, row);
                }
            }
        }
    })
    .map_err(|e| error_chain(&e))?;
    let same = back
        .into_inner()
        .is_some_and(|(_, h)| h.values() == hashes.values())
        && back_meta == metadata;
    if !same {
        return Err(format!(
            "{}: the recording read back differs from the one imported (a drivebench bug)",
            label.display()
        ));
    }
    drop(mapped);
    pending
        .commit()
        .map_err(|e| error_chain(&cannot_write(e)))?;
    Ok(report)
}
