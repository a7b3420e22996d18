//! `drivebench import`: vehicle logs into drivebench recordings
//! (`docs/import.md`).
//!
//! A log is read into timed samples — from a CSV file ([`csv_source`]) or a
//! `candump -l` log decoded with a DBC file ([`candump`], [`dbc`]) — as a
//! mapping file says ([`mapping`]); the samples are put on the logging grid
//! and resampled onto the firmware's rates under explicit policies
//! ([`resample`]); the result is the recording `synth` writes
//! (`docs/recording-format.md`), with the log's provenance in its metadata
//! ([`provenance`]). The thesis' own logs came over CAN from the controller:
//! a 20 ms frame, or 500 µs samples buffered in RAM with CPU timestamps and
//! sent 40 at a time every 20 ms (§5.1, §5.2.1).

pub mod candump;
pub mod csv_source;
pub mod dbc;
pub mod files;
pub mod mapping;
pub mod provenance;
pub mod resample;

use std::fmt;

use crate::recording::Recording;
pub use mapping::Mapping;
pub use resample::Report;

/// Where in the log a problem is.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportError {
    /// The file (log, mapping or DBC).
    pub file: String,
    /// `line 12`, `line 12, column `torque_nm``, `signal `hall_rpm``…
    pub place: Option<String>,
    /// The sample's time from the log's epoch, ns.
    pub time_ns: Option<i128>,
    pub message: String,
}

impl fmt::Display for ImportError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: ", self.file)?;
        if let Some(p) = &self.place {
            write!(f, "{p}: ")?;
        }
        if let Some(t) = self.time_ns {
            write!(f, "at t = {}: ", fmt_time(t))?;
        }
        f.write_str(&self.message)
    }
}

impl std::error::Error for ImportError {}

impl ImportError {
    pub fn new(file: &str, message: impl Into<String>) -> Self {
        ImportError {
            file: file.to_string(),
            place: None,
            time_ns: None,
            message: message.into(),
        }
    }
    pub fn at(file: &str, place: impl Into<String>, message: impl Into<String>) -> Self {
        ImportError {
            file: file.to_string(),
            place: Some(place.into()),
            time_ns: None,
            message: message.into(),
        }
    }
    pub fn time(mut self, t_ns: i128) -> Self {
        self.time_ns = Some(t_ns);
        self
    }
}

/// A time in seconds with its microseconds, `12.345678 s`.
pub fn fmt_time(t_ns: i128) -> String {
    let sign = if t_ns < 0 { "-" } else { "" };
    let a = t_ns.unsigned_abs();
    format!(
        "{sign}{}.{:06} s",
        a / 1_000_000_000,
        (a % 1_000_000_000) / 1000
    )
}

/// One sample of a log: where it was read, its time (ns in the log's time
/// base, before the epoch) and its raw values, in [`resample::Slots`] order.
#[derive(Debug, Clone, PartialEq)]
pub struct RawSample {
    pub line: usize,
    pub time_ns: i128,
    pub values: Vec<f64>,
}

/// A log read into samples.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RawLog {
    pub samples: Vec<RawSample>,
    /// Lines read.
    pub lines: usize,
    /// Lines skipped: blank and comment lines, frames of other CAN ids.
    pub skipped: usize,
    /// What was skipped, for the report.
    pub skipped_what: String,
}

/// The inputs of an import: the log's bytes and name, the mapping's text
/// and name, and for a candump log the DBC's text and name.
pub struct Inputs<'a> {
    pub log_name: &'a str,
    pub log: &'a [u8],
    pub mapping_name: &'a str,
    pub mapping_text: &'a str,
    pub dbc: Option<(&'a str, &'a str)>,
}

/// An import's result: the recording and what was done.
#[derive(Debug, Clone)]
pub struct Imported {
    pub recording: Recording,
    pub report: Report,
}

/// Imports a log in memory: parse the mapping, read the samples, resample
/// them under the policies, and attach the provenance.
pub fn import(inp: &Inputs) -> Result<Imported, ImportError> {
    let open = || Ok(Box::new(inp.log) as Box<dyn std::io::Read>);
    let mut channels: Vec<crate::recording::Channel> = Vec::new();
    let (report, metadata) = import_into(
        &Source {
            log_name: inp.log_name,
            open: &open,
            mapping_name: inp.mapping_name,
            mapping_text: inp.mapping_text,
            dbc: inp.dbc,
        },
        &mut |block| {
            resample::append_block(&mut channels, block);
            Ok(())
        },
    )?;
    Ok(Imported {
        recording: Recording { channels, metadata },
        report,
    })
}

/// Opens a log's bytes again, for each pass over it.
pub type Open<'a> = &'a dyn Fn() -> std::io::Result<Box<dyn std::io::Read + 'a>>;

/// The inputs of a streamed import: the log's opener and name, the
/// mapping's text and name, and for a candump log the DBC's text and name.
pub struct Source<'a> {
    pub log_name: &'a str,
    pub open: Open<'a>,
    pub mapping_name: &'a str,
    pub mapping_text: &'a str,
    pub dbc: Option<(&'a str, &'a str)>,
}

/// The metadata records of a recording, by name.
pub type Metadata = std::collections::BTreeMap<String, std::collections::BTreeMap<String, String>>;

/// Imports a log a record at a time: parse the mapping, then resample the
/// samples under the policies in passes over the log
/// ([`resample::resample_into`]), the recording's channels handed to `sink` a
/// block at a time; gives the report and the recording's metadata (its
/// provenance). Memory does not grow with the log.
pub fn import_into(
    src: &Source,
    sink: &mut dyn FnMut(&[crate::recording::Channel]) -> Result<(), ImportError>,
) -> Result<(Report, Metadata), ImportError> {
    let mapping = Mapping::parse(src.mapping_text, src.mapping_name).map_err(|m| ImportError {
        file: src.mapping_name.to_string(),
        place: None,
        time_ns: None,
        message: m
            .strip_prefix(&format!("{}: ", src.mapping_name))
            .unwrap_or(&m)
            .to_string(),
    })?;
    let slots = resample::Slots::of(&mapping);
    let file = src.log_name;
    let (report, tally) = match mapping.log.format {
        mapping::Format::Csv => {
            if src.dbc.is_some() {
                return Err(ImportError::new(
                    src.mapping_name,
                    "log.format = \"csv\" takes no --dbc (the DBC decodes candump logs)",
                ));
            }
            let mut log = csv_source::CsvLog::new(src.open, file, &mapping, &slots);
            let r = resample::resample_into(&mut log, file, &mapping, &slots, sink)?;
            (r, log.tally)
        }
        mapping::Format::Candump => {
            let (dbc_name, dbc_text) = src.dbc.ok_or_else(|| {
                ImportError::new(
                    src.mapping_name,
                    "log.format = \"candump\" needs a DBC file (--dbc FILE.dbc)",
                )
            })?;
            let decoder = dbc::Decoder::new(dbc_text, dbc_name, &mapping, &slots)?;
            let mut log = candump::CandumpLog::new(src.open, file, &decoder);
            let r = resample::resample_into(&mut log, file, &mapping, &slots, sink)?;
            (r, log.tally)
        }
    };
    let metadata = Metadata::from([
        (
            crate::recording::META_RUN.to_string(),
            resample::run_metadata(file),
        ),
        (
            provenance::META_IMPORT.to_string(),
            provenance::record(src, &tally, &report),
        ),
    ]);
    Ok((report, metadata))
}

/// What a whole pass read of a log: its size, its lines and its FNV-1a 64.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Tally {
    pub bytes: u64,
    newlines: usize,
    last: Option<u8>,
    pub fnv1a64: u64,
}

impl Tally {
    /// The lines: newlines, and one more for a last line without one
    /// ([`count_lines`]).
    pub fn lines(&self) -> usize {
        self.newlines + usize::from(self.last.is_some_and(|b| b != b'\n'))
    }
}

/// A reader that tallies the bytes read through it.
pub struct Counting<'a> {
    inner: Box<dyn std::io::Read + 'a>,
    tally: Tally,
    fnv: crate::util::fnv::Fnv1a,
}

impl<'a> Counting<'a> {
    pub fn new(inner: Box<dyn std::io::Read + 'a>) -> Self {
        Counting {
            inner,
            tally: Tally::default(),
            fnv: crate::util::fnv::Fnv1a::new(),
        }
    }

    /// The tally of what was read.
    pub fn done(self) -> Tally {
        Tally {
            fnv1a64: self.fnv.value(),
            ..self.tally
        }
    }
}

impl std::io::Read for Counting<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        let got = &buf[..n];
        self.tally.bytes += n as u64;
        self.tally.newlines += got.iter().filter(|&&b| b == b'\n').count();
        if let Some(&b) = got.last() {
            self.tally.last = Some(b);
        }
        self.fnv.write_bytes(got);
        Ok(n)
    }
}

/// The lines of a text: newlines, and one more for a last line without one.
pub fn count_lines(bytes: &[u8]) -> usize {
    let n = bytes.iter().filter(|&&b| b == b'\n').count();
    n + usize::from(bytes.last().is_some_and(|&b| b != b'\n'))
}
