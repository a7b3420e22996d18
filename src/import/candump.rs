//! `candump -l` logs (can-utils): one frame a line,
//! `(1703059200.123456) can0 1A0#0102030405060708`: the receive time in
//! seconds, the interface, the CAN id in hex (3 digits standard, 8
//! extended), `#` and the data bytes in hex (`##F` for CAN FD with its flag
//! nibble, `#R` for a remote frame). Frames of the mapped DBC message become
//! samples; frames of other ids are counted and skipped. Anything else is
//! an error naming the line.

use super::dbc::Decoder;
use super::resample::{Counts, Samples};
use super::{Counting, ImportError, Open, RawLog, RawSample, Tally};

/// One frame of a candump log.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub time_ns: i128,
    pub id: u32,
    pub extended: bool,
    pub data: Vec<u8>,
}

fn hex_byte(b: &[u8]) -> Option<u8> {
    let d = |c: u8| (c as char).to_digit(16);
    Some((d(b[0])? * 16 + d(b[1])?) as u8)
}

/// Parses one line; `Ok(None)` for a blank line.
pub fn parse_line(line: &str) -> Result<Option<Frame>, String> {
    let line = line.trim_end_matches('\r');
    if line.trim().is_empty() {
        return Ok(None);
    }
    let rest = line
        .strip_prefix('(')
        .ok_or("not a candump -l line: expected `(SECONDS.MICROS) IFACE ID#DATA`")?;
    let (ts, rest) = rest.split_once(')').ok_or("no `)` after the timestamp")?;
    let time_ns = super::resample::parse_decimal_ns(ts, 1_000_000_000)
        .filter(|&t| t >= 0)
        .ok_or_else(|| format!("timestamp `{ts}` is not a decimal number of seconds"))?;
    let mut parts = rest.split_ascii_whitespace();
    let _iface = parts.next().ok_or("no interface after the timestamp")?;
    let frame = parts.next().ok_or("no frame after the interface")?;
    if let Some(extra) = parts.next() {
        // candump -l may append a direction flag (T/R) for CAN XL/echo
        if !(extra == "T" || extra == "R") || parts.next().is_some() {
            return Err(format!("unexpected `{extra}` after the frame"));
        }
    }
    let (id, data) = frame
        .split_once('#')
        .ok_or_else(|| format!("frame `{frame}` has no `#` between id and data"))?;
    let extended = match id.len() {
        3 => false,
        8 => true,
        _ => {
            return Err(format!(
                "CAN id `{id}`: 3 hex digits (standard) or 8 (extended)"
            ))
        }
    };
    let id_v = u32::from_str_radix(id, 16)
        .ok()
        .filter(|&v| if extended { v < 1 << 29 } else { v < 1 << 11 })
        .ok_or_else(|| format!("CAN id `{id}` is not an 11- or 29-bit hex id"))?;
    let data = if let Some(fd) = data.strip_prefix('#') {
        // CAN FD: a flag nibble, then the data
        fd.get(1..).ok_or("CAN FD frame without its flag nibble")?
    } else if data.starts_with('R') {
        ""
    } else {
        data
    };
    let b = data.as_bytes();
    if b.len() % 2 != 0 || b.len() > 128 {
        return Err(format!("data `{data}` is not whole hex bytes (at most 64)"));
    }
    let bytes = b
        .chunks(2)
        .map(hex_byte)
        .collect::<Option<Vec<u8>>>()
        .ok_or_else(|| format!("data `{data}` is not hex"))?;
    Ok(Some(Frame {
        time_ns,
        id: id_v,
        extended,
        data: bytes,
    }))
}

/// Reads the samples of a candump log: each frame of the decoder's message.
pub fn read(bytes: &[u8], file: &str, dec: &Decoder) -> Result<RawLog, ImportError> {
    let open = || Ok(Box::new(bytes) as Box<dyn std::io::Read>);
    RawLog::read_all(&mut CandumpLog::new(&open, file, dec))
}

/// A candump log read from its source a line at a time at each pass;
/// `tally` is the bytes of the last whole pass. The first pass checks the
/// whole log is UTF-8 text before it parses a line (the error then names
/// the first line that is not, whatever comes before it).
pub struct CandumpLog<'a, 'o> {
    open: Open<'o>,
    file: &'a str,
    dec: &'a Decoder,
    text_checked: bool,
    pub tally: Tally,
}

impl<'a, 'o> CandumpLog<'a, 'o> {
    pub fn new(open: Open<'o>, file: &'a str, dec: &'a Decoder) -> Self {
        CandumpLog {
            open,
            file,
            dec,
            text_checked: false,
            tally: Tally::default(),
        }
    }

    /// The log's lines, each handed to `f` with its number (from 1),
    /// without its newline.
    fn lines(
        &mut self,
        mut f: impl FnMut(usize, &[u8]) -> Result<(), ImportError>,
    ) -> Result<(), ImportError> {
        use std::io::BufRead;
        let file = self.file;
        let io = |e: std::io::Error| ImportError::new(file, e.to_string());
        let input = (self.open)().map_err(io)?;
        let mut input = std::io::BufReader::with_capacity(1 << 16, Counting::new(input));
        let mut buf = Vec::new();
        let mut line = 0;
        loop {
            buf.clear();
            if input.read_until(b'\n', &mut buf).map_err(io)? == 0 {
                break;
            }
            line += 1;
            if buf.last() == Some(&b'\n') {
                buf.pop();
            }
            f(line, &buf)?;
        }
        self.tally = input.into_inner().done();
        Ok(())
    }
}

impl Samples for CandumpLog<'_, '_> {
    fn each(
        &mut self,
        f: &mut dyn FnMut(&RawSample) -> Result<(), ImportError>,
    ) -> Result<Counts, ImportError> {
        let (file, dec) = (self.file, self.dec);
        if !self.text_checked {
            self.lines(|line: usize, b: &[u8]| {
                std::str::from_utf8(b).map(|_| ()).map_err(|_| {
                    ImportError::at(
                        file,
                        format!("line {line}"),
                        "not UTF-8 text (a candump -l log is text)",
                    )
                })
            })?;
            self.text_checked = true;
        }
        let mut out = Counts {
            skipped_what: "blank lines and frames of other CAN ids".into(),
            ..Counts::default()
        };
        let mut sample = RawSample {
            line: 0,
            time_ns: 0,
            values: Vec::with_capacity(dec.signals.len()),
        };
        self.lines(|line: usize, b: &[u8]| {
            let l = std::str::from_utf8(b).unwrap_or("");
            let at = |m: String| ImportError::at(file, format!("line {line}"), m);
            let Some(fr) = parse_line(l).map_err(at)? else {
                out.skipped += 1;
                return Ok(());
            };
            if fr.id != dec.id || fr.extended != dec.extended {
                out.skipped += 1;
                return Ok(());
            }
            if fr.data.len() != dec.size {
                return Err(at(format!(
                    "frame {:X} of {} has {} data bytes; the DBC ({}) says {}",
                    fr.id,
                    dec.message,
                    fr.data.len(),
                    dec.dbc_name,
                    dec.size
                ))
                .time(fr.time_ns));
            }
            sample.time_ns = match &dec.time {
                None => fr.time_ns,
                Some(s) => {
                    let v = s.value(&fr.data).unwrap_or(f64::NAN) * dec.time_unit_ns as f64;
                    if !v.is_finite() || v.abs() > 4.6e18 {
                        return Err(at("the time signal is out of range".into()).time(fr.time_ns));
                    }
                    v.round() as i128
                }
            };
            sample.line = line;
            sample.values.clear();
            sample.values.extend(
                dec.signals
                    .iter()
                    .map(|s| s.value(&fr.data).unwrap_or(f64::NAN)),
            );
            f(&sample)
        })?;
        out.lines = self.tally.lines();
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_candump_lines() {
        let f = parse_line("(1703059200.000500) can0 1A0#0102FF")
            .unwrap()
            .unwrap();
        assert_eq!(f.time_ns, 1_703_059_200_000_500_000);
        assert_eq!((f.id, f.extended), (0x1A0, false));
        assert_eq!(f.data, vec![1, 2, 255]);
        let f = parse_line("(0.1) vcan0 18FEF100#").unwrap().unwrap();
        assert_eq!((f.id, f.extended, f.data.len()), (0x18FEF100, true, 0));
        let f = parse_line("(0.1) can1 123##1AABB").unwrap().unwrap();
        assert_eq!(f.data, vec![0xAA, 0xBB]);
        assert_eq!(parse_line("   ").unwrap(), None);
        for bad in [
            "1703059200.0 can0 1A0#01",
            "(x) can0 1A0#01",
            "(1.0) can0 1A0#0",
            "(1.0) can0 1A0#GG",
            "(1.0) can0 1A00#01",
            "(1.0) can0 800#01",
            "(1.0) can0",
            "(1.0) can0 1A0#01 junk",
            "(-1.0) can0 1A0#01",
        ] {
            assert!(parse_line(bad).is_err(), "{bad}");
        }
    }
}
