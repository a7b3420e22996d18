//! CSV logs (the `csv` crate): a header row naming the columns, one sample
//! per row; `#` comment lines and blank lines are skipped. Every error names
//! the line and the column. The log is read a record at a time, from its
//! file or its bytes, once for each pass of the resampling.

use super::mapping::{time_unit_ns, Mapping};
use super::resample::{parse_decimal_ns, Counts, Samples, Slots};
use super::{Counting, ImportError, Open, RawLog, RawSample, Tally};

/// Reads the samples of a CSV log as the mapping names its columns.
pub fn read(bytes: &[u8], file: &str, m: &Mapping, slots: &Slots) -> Result<RawLog, ImportError> {
    let open = || Ok(Box::new(bytes) as Box<dyn std::io::Read>);
    RawLog::read_all(&mut CsvLog::new(&open, file, m, slots))
}

/// A CSV log read from its source at each pass; `tally` is the bytes of
/// the last whole pass.
pub struct CsvLog<'a, 'o> {
    open: Open<'o>,
    file: &'a str,
    m: &'a Mapping,
    slots: &'a Slots,
    pub tally: Tally,
}

impl<'a, 'o> CsvLog<'a, 'o> {
    pub fn new(open: Open<'o>, file: &'a str, m: &'a Mapping, slots: &'a Slots) -> Self {
        CsvLog {
            open,
            file,
            m,
            slots,
            tally: Tally::default(),
        }
    }
}

impl Samples for CsvLog<'_, '_> {
    fn each(
        &mut self,
        f: &mut dyn FnMut(&RawSample) -> Result<(), ImportError>,
    ) -> Result<Counts, ImportError> {
        let (file, m) = (self.file, self.m);
        let input = (self.open)().map_err(|e| ImportError::new(file, e.to_string()))?;
        let mut input = Counting::new(input);
        let c = each(&mut input, file, m, self.slots, f)?;
        self.tally = input.done();
        Ok(Counts {
            lines: self.tally.lines(),
            ..c
        })
    }
}

/// One pass over the records of a CSV log (`lines` left 0: the reader's
/// tally counts them).
fn each(
    input: impl std::io::Read,
    file: &str,
    m: &Mapping,
    slots: &Slots,
    f: &mut dyn FnMut(&RawSample) -> Result<(), ImportError>,
) -> Result<Counts, ImportError> {
    let delimiter = m.log.delimiter.unwrap_or(',');
    if !delimiter.is_ascii() {
        return Err(ImportError::new(
            file,
            format!("delimiter `{delimiter}` is not ASCII"),
        ));
    }
    let mut r = csv::ReaderBuilder::new()
        .delimiter(delimiter as u8)
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .flexible(false)
        .from_reader(input);
    let csv_err = |e: csv::Error| {
        let line = e.position().map(|p| p.line());
        let msg = match e.kind() {
            csv::ErrorKind::UnequalLengths {
                expected_len, len, ..
            } => {
                format!("{len} fields where the header has {expected_len}")
            }
            csv::ErrorKind::Utf8 { .. } => "not UTF-8 text".to_string(),
            _ => e.to_string(),
        };
        match line {
            Some(l) => ImportError::at(file, format!("line {l}"), msg),
            None => ImportError::new(file, msg),
        }
    };
    let header = r.headers().map_err(csv_err)?.clone();
    if header.is_empty() || header.iter().all(|h| h.is_empty()) {
        return Err(ImportError::at(
            file,
            "line 1",
            "no header row (the mapping names columns)",
        ));
    }
    let have = || header.iter().collect::<Vec<_>>().join(", ");
    let find = |name: &str, what: &str| -> Result<usize, ImportError> {
        header.iter().position(|h| h == name).ok_or_else(|| {
            ImportError::at(
                file,
                format!("column `{name}`"),
                format!(
                    "no such column in the header for {what} (it has: {})",
                    have()
                ),
            )
        })
    };
    let time_col = find(m.time.column.as_deref().unwrap_or(""), "time")?;
    let mut cols = Vec::with_capacity(slots.list.len());
    for s in &slots.list {
        cols.push(find(
            s.source.column.as_deref().unwrap_or(""),
            &s.source.name(),
        )?);
    }
    let unit_ns = time_unit_ns(&m.time.unit).unwrap_or(1);
    let mut out = Counts {
        skipped_what: "comment and blank lines".into(),
        ..Counts::default()
    };
    let mut sample = RawSample {
        line: 0,
        time_ns: 0,
        values: Vec::with_capacity(cols.len()),
    };
    let mut rec = csv::StringRecord::new();
    let mut last_line = 1usize;
    while r.read_record(&mut rec).map_err(csv_err)? {
        let line = rec.position().map_or(0, |p| p.line()) as usize;
        if line > last_line + 1 {
            out.skipped += line - last_line - 1;
        }
        last_line = line;
        let cell = |c: usize| rec.get(c).unwrap_or("");
        let time_ns = parse_decimal_ns(cell(time_col), unit_ns).ok_or_else(|| {
            ImportError::at(
                file,
                format!("line {line}, column `{}`", &header[time_col]),
                format!(
                    "`{}` is not a decimal time in {}",
                    cell(time_col),
                    m.time.unit
                ),
            )
        })?;
        sample.values.clear();
        for &c in &cols {
            let text = cell(c);
            let v: f64 = text
                .parse()
                .ok()
                .filter(|v: &f64| v.is_finite())
                .ok_or_else(|| {
                    ImportError::at(
                        file,
                        format!("line {line}, column `{}`", &header[c]),
                        format!("`{text}` is not a finite number"),
                    )
                    .time(time_ns)
                })?;
            sample.values.push(v);
        }
        sample.line = line;
        sample.time_ns = time_ns;
        f(&sample)?;
    }
    Ok(out)
}
