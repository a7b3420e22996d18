//! The binary message encoding of a recording: ROS 2 CDR (XCDR1,
//! little-endian) with a `ros2msg` schema per channel, which Foxglove, the
//! `mcap` CLI and the ROS 2 tools read without drivebench code.
//!
//! A message is the 4-byte encapsulation header `00 01 00 00` (CDR_LE, no
//! options), then the channel's fields in schema order, each aligned to its
//! own size counted from the end of the header: a number field is a
//! `float64`, an integer field (a count, a mode) an `int64`, a boolean a
//! `bool` (one byte, 0 or 1). No trailing padding is written; up to three
//! zero bytes of it (to a multiple of 4, as some ROS 2 writers add) are
//! accepted.
//!
//! The values are those the JSON encoding gives back: a number is stored
//! quantised to its field's resolution (`FieldKind::quantise`, with −0
//! written as 0), which is exactly the `f64` the JSON text of that number
//! reads as (the nearest double to n/10^d, the one correctly rounded
//! division n/10^d); a count is the same integer. A recording written in
//! either encoding therefore replays to the same frames, bit for bit.
//!
//! The reader is as strict as the JSON one: the length must be the
//! layout's, every number finite, every count within its field's range,
//! every boolean 0 or 1; the error names the field.

use super::{Field, FieldKind};
use crate::recording::schema::ChannelSpec;

/// The MCAP message encoding of CDR channels.
pub const MESSAGE_ENCODING: &str = "cdr";
/// The MCAP schema encoding of CDR channels.
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// The encapsulation header: CDR little-endian (0x0001), options 0.
const HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// The wire type of a field.
fn wire(kind: FieldKind) -> (&'static str, usize) {
    match kind {
        FieldKind::Number { .. } => ("float64", 8),
        FieldKind::Integer { .. } => ("int64", 8),
        FieldKind::Bool => ("bool", 1),
    }
}

/// The ROS 2 schema name of a channel: `drivebench/msg/TorqueDemand` for
/// the JSON schema `drivebench.TorqueDemand`.
pub fn schema_name(spec: &ChannelSpec) -> String {
    spec.schema_name.replacen('.', "/msg/", 1)
}

/// The `ros2msg` schema text of a channel: a comment with the channel's
/// description, then per field a comment (description and unit) and its
/// declaration.
pub fn schema_text(spec: &ChannelSpec) -> String {
    let mut s = format!("# {}\n", spec.description);
    for f in spec.fields {
        let unit = if f.unit.is_empty() {
            String::new()
        } else {
            format!(" [{}]", f.unit)
        };
        s.push_str(&format!(
            "# {}{unit}\n{} {}\n",
            f.description,
            wire(f.kind).0,
            f.name
        ));
    }
    s
}

/// Where each field of a channel sits in a message, and the message's
/// length (header included).
#[derive(Debug, Clone)]
pub struct Layout {
    /// Per field: its kind and the byte offset of its value in the message.
    slots: Vec<(FieldKind, usize)>,
    len: usize,
}

/// A [`Layout`] specialised for one channel's messages and the fields a
/// reader wants of them: its fields sorted by kind, so each kind is checked
/// and copied in a loop of its own with no per-field dispatch, and an
/// unwanted field's value masked to 0 rather than branched on (the
/// per-field `match` over a kind tag and the wanted flag was most of a CDR
/// message's decoding).
#[derive(Debug, Clone, Default)]
pub struct Plan {
    /// `float64` fields: where, to which value, the mask of its bits.
    numbers: Vec<Word>,
    /// `int64` fields, with their range.
    integers: Vec<(Word, i64, i64)>,
    /// `bool` fields.
    bools: Vec<Word>,
    /// The bytes every word lies within (the largest `at` + its size)…
    reach: usize,
    /// …and the values every `to` lies within (the largest + 1): checked
    /// once per message, so each word is read without a check of its own.
    width: usize,
}

/// Where a field's value sits in a message (`at`), its index in the row
/// (`to`), and all ones when it is wanted, else 0 (a value reads as 0).
#[derive(Debug, Clone, Copy)]
struct Word {
    at: u32,
    to: u32,
    mask: u64,
}

/// The exponent bits of an `f64`: all set is an infinity or a NaN.
const EXPONENT: u64 = 0x7ff0_0000_0000_0000;

impl Layout {
    pub fn new(fields: &[Field]) -> Layout {
        let mut at = 0usize;
        let slots: Vec<(FieldKind, usize)> = fields
            .iter()
            .map(|f| {
                let size = wire(f.kind).1;
                at = at.div_ceil(size) * size;
                let slot = (f.kind, HEADER.len() + at);
                at += size;
                slot
            })
            .collect();
        Layout {
            slots,
            len: HEADER.len() + at,
        }
    }

    /// The decoder's fast path for this layout, with the fields `wanted`
    /// copied (the others checked, reading as 0).
    pub fn plan(&self, wanted: &[bool]) -> Plan {
        let mut plan = Plan::default();
        for (i, (&(kind, at), &w)) in self.slots.iter().zip(wanted).enumerate() {
            let at = u32::try_from(at).expect("a layout is a few hundred bytes");
            let to = u32::try_from(i).expect("a few fields");
            let word = Word {
                at,
                to,
                mask: if w { u64::MAX } else { 0 },
            };
            plan.reach = plan.reach.max(at as usize + wire(kind).1);
            plan.width = plan.width.max(i + 1);
            match kind {
                FieldKind::Number { .. } => plan.numbers.push(word),
                FieldKind::Integer { min, max } => plan.integers.push((word, min, max)),
                FieldKind::Bool => plan.bools.push(word),
            }
        }
        plan
    }

    /// The length of a message, bytes.
    pub fn size(&self) -> usize {
        self.len
    }

    /// Appends the message of one row to `buf` (`fields` name the values in
    /// the error of a non-finite one).
    #[inline]
    pub fn encode(&self, fields: &[Field], row: &[f64], buf: &mut Vec<u8>) -> Result<(), String> {
        let start = buf.len();
        buf.resize(start + self.len, 0);
        let out = &mut buf[start..];
        out[..4].copy_from_slice(&HEADER);
        for ((&(kind, at), &v), f) in self.slots.iter().zip(row).zip(fields) {
            if !v.is_finite() {
                buf.truncate(start);
                return Err(format!("field {} is {v}", f.name));
            }
            match kind {
                FieldKind::Number { .. } => {
                    // + 0.0 turns -0 into 0, as the JSON text has it
                    let q = kind.quantise(v) + 0.0;
                    out[at..at + 8].copy_from_slice(&q.to_le_bytes());
                }
                FieldKind::Integer { .. } => {
                    let n = crate::util::num::round(v) as i64;
                    out[at..at + 8].copy_from_slice(&n.to_le_bytes());
                }
                FieldKind::Bool => out[at] = u8::from(v != 0.0),
            }
        }
        Ok(())
    }

    /// Decodes one message into `row`, one value per field; a field not
    /// `wanted` is checked all the same and reads as 0.
    #[inline]
    pub fn decode_into(
        &self,
        plan: &Plan,
        fields: &[Field],
        wanted: &[bool],
        data: &[u8],
        row: &mut [f64],
    ) -> Result<(), String> {
        if data.len() != self.len || data[..4] != HEADER {
            self.framing(data)?;
        }
        if plan.fast(&data[..self.len], row) {
            return Ok(());
        }
        // a field refused: found again, in field order, and named
        for (((&(kind, at), f), &w), v) in self.slots.iter().zip(fields).zip(wanted).zip(row) {
            let Some(x) = value(kind, data, at) else {
                return Err(refusal(kind, &f.name, data, at));
            };
            *v = if w { x } else { 0.0 };
        }
        Ok(())
    }

    /// [`Layout::decode_into`] of a message as drivebench writes it (the
    /// layout's length, the little-endian header) whose every field is
    /// taken: true with the values in `row`; false for anything else, which
    /// `decode_into` then reads again for the values or the error.
    #[inline]
    pub fn decode_fast(&self, plan: &Plan, data: &[u8], row: &mut [f64]) -> bool {
        data.len() == self.len && data.get(..4) == Some(&HEADER[..]) && plan.fast(data, row)
    }

    /// A message not as drivebench writes it: its length the layout's or
    /// padded to a multiple of 4 with zeros, and the little-endian header;
    /// else why not.
    #[cold]
    #[inline(never)]
    fn framing(&self, data: &[u8]) -> Result<(), String> {
        if data.len() != self.len {
            let padded = self.len.div_ceil(4) * 4;
            if data.len() != padded || data[self.len..].iter().any(|&b| b != 0) {
                return Err(self.length_error(data));
            }
        }
        if data[..4] != HEADER {
            return Err(header_error(&data[..4]));
        }
        Ok(())
    }

    #[cold]
    fn length_error(&self, data: &[u8]) -> String {
        let what = if data.len() < self.len {
            "truncated"
        } else {
            "too long"
        };
        format!(
            "CDR message {what}: {} bytes, the schema's layout is {} bytes",
            data.len(),
            self.len
        )
    }
}

impl Plan {
    /// [`Layout::decode_into`] of a message whose framing is checked
    /// (`data` the layout's length): the values, or None when a field is
    /// refused (the slow path then says which and why). The same checks as
    /// [`value`]'s, each kind's merged into one test at the end.
    #[inline]
    fn fast(&self, data: &[u8], row: &mut [f64]) -> bool {
        self.fields(data, row).is_some_and(|bad| !bad)
    }

    /// The values of [`Plan::fast`] into `row`, and whether some field is
    /// refused; None when `data` or `row` is shorter than the plan's words
    /// reach (not for a layout's plan and a message of its length).
    #[inline(always)]
    fn fields(&self, data: &[u8], row: &mut [f64]) -> Option<bool> {
        if data.len() < self.reach || row.len() < self.width {
            return None;
        }
        // SAFETY: every word of the plan has `at + 8 <= reach` (a bool's
        // `at + 1`) and `to < width` (`Layout::plan` made them so, and
        // nothing changes them after), and `data` and `row` are at least
        // that long, checked above.
        let word = |at: u32| -> u64 {
            let at = at as usize;
            u64::from_le_bytes(unsafe { *data.as_ptr().add(at).cast::<[u8; 8]>() })
        };
        let row = row.as_mut_ptr();
        let put = |to: u32, bits: u64| unsafe { *row.add(to as usize) = f64::from_bits(bits) };
        let mut bad = false;
        for w in &self.numbers {
            let b = word(w.at);
            bad |= b & EXPONENT == EXPONENT;
            put(w.to, b & w.mask);
        }
        for &(w, min, max) in &self.integers {
            let n = word(w.at) as i64;
            bad |= n < min || n > max;
            put(w.to, (n as f64).to_bits() & w.mask);
        }
        for w in &self.bools {
            let b = unsafe { *data.as_ptr().add(w.at as usize) };
            bad |= b > 1;
            put(w.to, f64::from(b).to_bits() & w.mask);
        }
        Some(bad)
    }
}

/// The value of a field of `kind` at `at` of a message (within its
/// length), or None when it is not one: a non-finite number, a count out
/// of its range, a `bool` byte other than 0 or 1.
#[inline(always)]
fn value(kind: FieldKind, data: &[u8], at: usize) -> Option<f64> {
    let word = || data[at..at + 8].try_into().map(u64::from_le_bytes).ok();
    match kind {
        FieldKind::Number { .. } => Some(f64::from_bits(word()?)).filter(|x| x.is_finite()),
        FieldKind::Integer { min, max } => {
            let n = word()? as i64;
            (min..=max).contains(&n).then_some(n as f64)
        }
        FieldKind::Bool => match data[at] {
            0 => Some(0.0),
            1 => Some(1.0),
            _ => None,
        },
    }
}

/// Why [`value`] gave None, naming the field.
#[cold]
fn refusal(kind: FieldKind, name: &str, data: &[u8], at: usize) -> String {
    // (a number's 8 bytes are within the message: its length was checked)
    let word = || u64::from_le_bytes(data[at..at + 8].try_into().expect("8 bytes"));
    match kind {
        FieldKind::Number { .. } => {
            format!(
                "field {name}: {} is not a finite number",
                f64::from_bits(word())
            )
        }
        FieldKind::Integer { min, max } => {
            format!(
                "field {name}: {} is out of range ({min}..={max})",
                word() as i64
            )
        }
        FieldKind::Bool => format!("field {name}: bool byte {:#04x} is not 0 or 1", data[at]),
    }
}

#[cold]
fn header_error(h: &[u8]) -> String {
    match h {
        [0, 0, ..] => "CDR message is big-endian (CDR_BE); only little-endian CDR is read".into(),
        [0, 1, ..] => format!(
            "CDR encapsulation options {:02x} {:02x}: expected 00 00",
            h[2], h[3]
        ),
        _ => format!(
            "CDR encapsulation header {:02x} {:02x}: expected 00 01 (CDR little-endian)",
            h[0], h[1]
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::schema::{spec, CHANNELS, DRIVER, TRUTH};

    #[test]
    fn layouts_align_each_field_to_its_size() {
        // 5 float64, a bool, 7 bytes of padding, 2 float64
        assert_eq!(Layout::new(&spec(TRUTH).unwrap().fields()).size(), 4 + 64);
        // int64, 2 float64, bool
        assert_eq!(Layout::new(&spec(DRIVER).unwrap().fields()).size(), 4 + 25);
        for s in CHANNELS {
            assert!(schema_text(s).lines().count() == 1 + 2 * s.fields.len());
            assert!(schema_name(s).starts_with("drivebench/msg/"));
        }
    }

    #[test]
    fn a_row_reads_back_as_its_json_text_reads() {
        for s in CHANNELS {
            let fields = s.fields();
            let l = Layout::new(&fields);
            for i in 0..2000i64 {
                let row: Vec<f64> = fields
                    .iter()
                    .enumerate()
                    .map(|(j, f)| {
                        let v = ((i * 7919 + j as i64 * 104_729) % 200_001 - 100_000) as f64
                            * 0.000_731_3;
                        match f.kind {
                            FieldKind::Integer { min, max } => {
                                v.round().clamp(min as f64, max as f64)
                            }
                            _ => v,
                        }
                    })
                    .collect();
                let mut buf = Vec::new();
                l.encode(&fields, &row, &mut buf).unwrap();
                let mut back = vec![0.0; fields.len()];
                let all = vec![true; fields.len()];
                l.decode_into(&l.plan(&all), &fields, &all, &buf, &mut back)
                    .unwrap();
                let mut json = Vec::new();
                super::super::JsonEncoder::new_for(&fields)
                    .message(&fields, &row, &mut json)
                    .unwrap();
                let mut via_json = Vec::new();
                super::super::message::decode_row(&fields, &json, &mut via_json).unwrap();
                let bits = |r: &[f64]| r.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&back), bits(&via_json), "{} row {i}", s.topic);
            }
        }
    }

    #[test]
    fn odd_messages_are_refused_with_the_field() {
        let fields = spec(DRIVER).unwrap().fields();
        let l = Layout::new(&fields);
        let mut buf = Vec::new();
        l.encode(&fields, &[1.0, 3.0, 2.5, 1.0], &mut buf).unwrap();
        let want = vec![true; 4];
        let mut row = vec![0.0; 4];
        let plan = l.plan(&want);
        let dec = |b: &[u8], row: &mut [f64]| l.decode_into(&plan, &fields, &want, b, row);
        dec(&buf, &mut row).unwrap();
        assert_eq!(row, [1.0, 3.0, 2.5, 1.0]);
        // a field not wanted reads as 0, and is checked all the same
        let some = [true, false, true, false];
        let part = l.plan(&some);
        l.decode_into(&part, &fields, &some, &buf, &mut row)
            .unwrap();
        assert_eq!(row, [1.0, 0.0, 2.5, 0.0]);
        let mut b = buf.clone();
        b[28] = 7;
        let e = l.decode_into(&part, &fields, &some, &b, &mut row);
        assert!(e.unwrap_err().contains("field brakes"));
        // zero padding to 4 bytes is taken
        let mut padded = buf.clone();
        padded.extend_from_slice(&[0, 0, 0]);
        dec(&padded, &mut row).unwrap();
        assert!(dec(&buf[..20], &mut row).unwrap_err().contains("truncated"));
        let mut long = buf.clone();
        long.push(0);
        assert!(dec(&long, &mut row).unwrap_err().contains("too long"));
        let mut b = buf.clone();
        b[1] = 0;
        assert!(dec(&b, &mut row).unwrap_err().contains("big-endian"));
        let mut b = buf.clone();
        b[4] = 2; // mode 2
        assert!(dec(&b, &mut row).unwrap_err().contains("field mode"));
        let mut b = buf.clone();
        b[28] = 7; // brakes
        assert!(dec(&b, &mut row).unwrap_err().contains("field brakes"));
        let mut b = buf.clone();
        b[12..20].copy_from_slice(&f64::NAN.to_le_bytes());
        assert!(dec(&b, &mut row)
            .unwrap_err()
            .contains("field speed_demand_rpm"));
    }
}
