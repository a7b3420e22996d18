//! Typed decoding of one JSON message into a row of its channel's fields.
//!
//! The decoder walks the JSON once, straight into `f64`s, with no generic
//! JSON value in between, and is stricter than the schema's JSON parser
//! needs to be:
//!
//! - a key that appears twice is refused (a generic map keeps the last one
//!   silently);
//! - a key the schema does not list, or a missing field, is refused;
//! - a number must be finite; an integer field (a count) must be written as
//!   an integer within its range — no fraction, no exponent form, nothing
//!   beyond 64 bits;
//! - a boolean field must be `true` or `false`.

use std::fmt;

use serde::de::{self, DeserializeSeed, MapAccess, Visitor};

use super::{Field, FieldKind};

/// Decodes `data` (one JSON object) into `row`, one value per field, in
/// field order. The error says which field and why.
pub fn decode_row(fields: &[Field], data: &[u8], row: &mut Vec<f64>) -> Result<(), String> {
    RowDecoder::new(fields).decode(data, row)
}

/// The decoder of one channel's messages: [`decode_row`] with the keys
/// built once, and a fast path for the form drivebench writes.
///
/// The fast path takes only the canonical text: `{"a":1.25,"b":3,...}`,
/// every field once in schema order, no whitespace, numbers as
/// `-?digits[.digits]` with a significand `m` of at most 2^53 and no
/// leading zero, booleans as `true`/`false`, integers within their field's
/// range. For those it gives the value serde_json gives: `m` over `10^d`
/// (d ≤ 18), both exact in an f64, is one correctly rounded division,
/// which is what both of serde_json's float paths return for it. Anything else —
/// other key orders, whitespace, exponents, long numbers, and every
/// malformed message — goes through the strict generic decoder, which
/// gives the same values or the error.
///
/// A decoder may want only some of the fields ([`RowDecoder::wanting`]):
/// a number field not wanted is checked by [`skip_number`], which takes
/// exactly the texts [`number_at`] takes without converting them (and
/// an integer or boolean field is read as ever), so what is refused, and
/// with which error, does not depend on what is wanted.
///
/// And when some number field is not wanted, the last message the fast
/// path took is kept as a template ([`Shape`]): a message of the same
/// shape — every byte that was not a digit the same, every digit a digit —
/// is the same canonical text but for its digits, so only what digits
/// decide is checked again (a leading zero, "-0", an integer's range) and
/// only the wanted fields are read; the rest is a few word operations per
/// 8 bytes. Anything else goes the fast path's way.
pub struct RowDecoder<'f> {
    fields: &'f [Field],
    /// `{"name":` for the first field, `,"name":` for the others.
    keys: Vec<Vec<u8>>,
    /// Per field: its value goes into the row (else the row holds 0).
    wanted: Vec<bool>,
    /// Some number field is not wanted: shapes are worth keeping.
    templates: bool,
    shape: Shape,
}

/// A message the fast path took, as the template of the next ones: its
/// bytes, which of them are digits of its numbers, and per field what its
/// digits leave to check. Every number in it has at most 7 integer digits
/// and 7 decimals (below 2^53: exact).
#[derive(Default)]
struct Shape {
    /// There is a template (the last message taken had one).
    valid: bool,
    bytes: Vec<u8>,
    /// 0xff at each byte that must stay as it is, 0 at each digit.
    fixed: Vec<u8>,
    checks: Vec<Check>,
}

/// What a field's value leaves to check in a message of a known shape.
#[derive(Clone, Copy)]
enum Check {
    /// Read (a wanted number, or an integer: its range), from `start`: a
    /// sign before `int_at`, then `int` integer digits and `frac` decimals.
    Read {
        start: usize,
        int_at: usize,
        int: usize,
        frac: usize,
    },
    /// A number not wanted: no leading zero (the first of several integer
    /// digits at `lead`), and when negative not all zeros ("-0").
    Skip {
        start: usize,
        lead: Option<usize>,
        negative: bool,
    },
    /// true or false, the text being the template's.
    Bool { start: usize },
}

const ONES: u64 = 0x0101_0101_0101_0101;

const POW10: [f64; 19] = [
    1.0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18,
];
/// Digits a `u64` holds whatever they are.
const MAX_DIGITS: usize = 18;

impl<'f> RowDecoder<'f> {
    pub fn new(fields: &'f [Field]) -> RowDecoder<'f> {
        Self::wanting(fields, vec![true; fields.len()])
    }

    /// A decoder that converts only the fields `wanted` marks (one flag per
    /// field); the others are checked all the same and read as 0.
    pub fn wanting(fields: &'f [Field], wanted: Vec<bool>) -> RowDecoder<'f> {
        assert_eq!(wanted.len(), fields.len(), "one flag per field");
        let keys = fields
            .iter()
            .enumerate()
            .map(|(k, f)| format!("{}\"{}\":", if k == 0 { '{' } else { ',' }, f.name).into_bytes())
            .collect();
        let templates = fields
            .iter()
            .zip(&wanted)
            .any(|(f, &w)| !w && matches!(f.kind, FieldKind::Number { .. }));
        RowDecoder {
            fields,
            keys,
            wanted,
            templates,
            shape: Shape::default(),
        }
    }

    /// Decodes one message into `row` (see [`decode_row`]).
    pub fn decode(&mut self, data: &[u8], row: &mut Vec<f64>) -> Result<(), String> {
        row.clear();
        row.resize(self.fields.len(), 0.0);
        self.decode_into(data, row)
    }

    /// Decodes one message into `row`, one value per field (0 for a field
    /// not wanted).
    #[inline]
    pub fn decode_into(&mut self, data: &[u8], row: &mut [f64]) -> Result<(), String> {
        debug_assert_eq!(row.len(), self.fields.len());
        if self.by_shape(data, row).is_some() {
            return Ok(());
        }
        if !self.fields.is_empty() && self.fast(data, row).is_some() {
            if self.templates {
                self.reshape(data);
            }
            return Ok(());
        }
        generic(self.fields, data, row)?;
        for (v, &w) in row.iter_mut().zip(&self.wanted) {
            if !w {
                *v = 0.0;
            }
        }
        Ok(())
    }

    /// The canonical form, or None (then the generic decoder decides).
    #[inline]
    fn fast(&self, data: &[u8], row: &mut [f64]) -> Option<()> {
        let mut at = 0usize;
        for (((f, key), out), &wanted) in self
            .fields
            .iter()
            .zip(&self.keys)
            .zip(row.iter_mut())
            .zip(&self.wanted)
        {
            if !has_at(data, at, key) {
                return None;
            }
            at += key.len();
            if !wanted && matches!(f.kind, FieldKind::Number { .. }) {
                at += skip_number(data, at)?;
                *out = 0.0;
                continue;
            }
            let v = match f.kind {
                FieldKind::Bool => {
                    if data[at..].starts_with(b"true") {
                        at += 4;
                        1.0
                    } else if data[at..].starts_with(b"false") {
                        at += 5;
                        0.0
                    } else {
                        return None;
                    }
                }
                kind => {
                    let (v, len) = number_at(data, at, kind)?;
                    at += len;
                    v
                }
            };
            *out = if wanted { v } else { 0.0 };
        }
        (data.len() == at + 1 && data[at] == b'}').then_some(())
    }

    /// A message of the template's shape, read; None for any other (then
    /// the fast path decides).
    #[inline]
    fn by_shape(&self, data: &[u8], row: &mut [f64]) -> Option<()> {
        let s = &self.shape;
        if !s.valid || data.len() != s.bytes.len() {
            return None;
        }
        // one pass without branches (vectorised): a fixed byte changed, or
        // a digit that is none
        let mut wrong = 0u8;
        for ((&b, &t), &fixed) in data.iter().zip(&s.bytes).zip(&s.fixed) {
            let not_digit = u8::from(b.wrapping_sub(b'0') > 9);
            wrong |= ((b ^ t) & fixed) | (not_digit & !fixed);
        }
        if wrong != 0 {
            return None;
        }
        for (((check, f), &wanted), out) in s
            .checks
            .iter()
            .zip(self.fields)
            .zip(&self.wanted)
            .zip(row.iter_mut())
        {
            match *check {
                Check::Read {
                    start,
                    int_at,
                    int,
                    frac,
                } => {
                    // the digits as `word_number` reads them, the value as
                    // `Parsed::value` gives it
                    if int > 1 && data[int_at] == b'0' {
                        return None;
                    }
                    let mut m = word_digits(word_at(data, int_at)?).1;
                    let mut len = int_at - start + int;
                    if frac > 0 {
                        m = m * POW10_U64[frac] + word_digits(word_at(data, int_at + int + 1)?).1;
                        len += 1 + frac;
                    }
                    let parsed = Parsed {
                        negative: int_at > start,
                        m,
                        decimals: frac,
                        len,
                    };
                    let (v, _) = parsed.value(&data[start..], f.kind)?;
                    *out = if wanted { v } else { 0.0 };
                }
                Check::Skip {
                    start,
                    negative: true,
                    ..
                } => {
                    skip_number(data, start)?;
                    *out = 0.0;
                }
                Check::Skip { lead, .. } => {
                    if lead.is_some_and(|p| data[p] == b'0') {
                        return None;
                    }
                    *out = 0.0;
                }
                Check::Bool { start } => {
                    *out = if wanted && data[start] == b't' {
                        1.0
                    } else {
                        0.0
                    };
                }
            }
        }
        Some(())
    }

    /// Makes the message the fast path took the template, unless a number
    /// in it has more than 7 integer digits or decimals (then there is
    /// none). Only the digits of its numbers may differ in a message of its
    /// shape (a key's digits are fixed bytes like the rest).
    fn reshape(&mut self, data: &[u8]) {
        let s = &mut self.shape;
        s.valid = false;
        s.bytes.clear();
        s.bytes.extend_from_slice(data);
        s.fixed.clear();
        s.fixed.resize(data.len(), 0xff);
        s.checks.clear();
        let run = |from: usize| {
            data[from..]
                .iter()
                .take_while(|c| c.is_ascii_digit())
                .count()
        };
        let mut at = 0;
        for ((f, key), &wanted) in self.fields.iter().zip(&self.keys).zip(&self.wanted) {
            at += key.len();
            let start = at;
            if f.kind == FieldKind::Bool {
                s.checks.push(Check::Bool { start });
                at += if data[at] == b't' { 4 } else { 5 };
                continue;
            }
            let negative = data[at] == b'-';
            let int_at = at + usize::from(negative);
            let int = run(int_at);
            s.fixed[int_at..int_at + int].fill(0);
            at = int_at + int;
            let mut frac = 0;
            if data.get(at) == Some(&b'.') {
                frac = run(at + 1);
                s.fixed[at + 1..at + 1 + frac].fill(0);
                at += 1 + frac;
            }
            if int > 7 || frac > 7 {
                return;
            }
            s.checks
                .push(if wanted || !matches!(f.kind, FieldKind::Number { .. }) {
                    Check::Read {
                        start,
                        int_at,
                        int,
                        frac,
                    }
                } else {
                    Check::Skip {
                        start,
                        lead: (int > 1).then_some(int_at),
                        negative,
                    }
                });
        }
        s.valid = true;
    }
}

/// `data[at..]` starts with `key`: compared a word at a time (keys are
/// short; a `memcmp` call costs more than the comparison).
#[inline(always)]
fn has_at(data: &[u8], at: usize, key: &[u8]) -> bool {
    let Some(d) = data.get(at..at + key.len()) else {
        return false;
    };
    let mut words = d.chunks_exact(8).zip(key.chunks_exact(8));
    let same = words.all(|(a, b)| {
        u64::from_ne_bytes(a.try_into().expect("8 bytes"))
            == u64::from_ne_bytes(b.try_into().expect("8 bytes"))
    });
    let tail = key.len() - key.len() % 8;
    same && d[tail..].iter().zip(&key[tail..]).all(|(a, b)| a == b)
}

/// [`number_at`] of a text that is only the number and what follows.
#[cfg(test)]
fn fast_number(b: &[u8], kind: FieldKind) -> Option<(f64, usize)> {
    number_at(b, 0, kind)
}

/// The number of the canonical form at `data[at..]`: its value and its
/// length, or None. The text before it is there to be read too, so a
/// number that ends the message is read a word at a time all the same.
#[inline]
fn number_at(data: &[u8], at: usize, kind: FieldKind) -> Option<(f64, usize)> {
    let b = &data[at..];
    if let Some(n) = word_number(data, at) {
        return n.value(b, kind);
    }
    let mut i = 0usize;
    let negative = b.first() == Some(&b'-');
    if negative {
        i = 1;
    }
    let int_start = i;
    let mut m: u64 = 0;
    while let Some(&c) = b.get(i) {
        if !c.is_ascii_digit() {
            break;
        }
        m = m * 10 + u64::from(c - b'0');
        i += 1;
        if i - int_start > MAX_DIGITS {
            return None;
        }
    }
    let int_digits = i - int_start;
    if int_digits == 0 || (int_digits > 1 && b[int_start] == b'0') {
        return None;
    }
    let mut decimals = 0usize;
    if b.get(i) == Some(&b'.') {
        i += 1;
        while let Some(&c) = b.get(i) {
            if !c.is_ascii_digit() {
                break;
            }
            m = m * 10 + u64::from(c - b'0');
            i += 1;
            decimals += 1;
            if int_digits + decimals > MAX_DIGITS {
                return None;
            }
        }
        if decimals == 0 {
            return None;
        }
    }
    Parsed {
        negative,
        m,
        decimals,
        len: i,
    }
    .value(b, kind)
}

/// A number's text read: sign, significand, decimals and length.
struct Parsed {
    negative: bool,
    m: u64,
    decimals: usize,
    len: usize,
}

/// The digits that begin `w` (8 bytes of text, the first in the low byte),
/// up to 8, and their value: a word at a time (the non-digit bytes found by
/// one add; the digits combined pairwise by three multiplies).
#[inline(always)]
fn word_digits(w: u64) -> (usize, u64) {
    let (len, x) = digit_run(w);
    if len == 0 {
        return (0, 0);
    }
    // the digits moved to the top bytes, zeros before them
    let y = x << (8 * (8 - len));
    let y = (y.wrapping_mul(10 << 8 | 1) >> 8) & 0x00ff_00ff_00ff_00ff;
    let y = (y.wrapping_mul(100 << 16 | 1) >> 16) & 0x0000_ffff_0000_ffff;
    let y = y.wrapping_mul(10_000 << 32 | 1) >> 32;
    (len, y)
}

/// How many digits begin `w` (8 bytes of text, the first in the low
/// byte), and the bytes less `'0'` (each digit's value).
#[inline(always)]
fn digit_run(w: u64) -> (usize, u64) {
    let x = w ^ (0x30 * ONES);
    // a byte above 9 (not a digit) gets its high bit; a carry out of such a
    // byte reaches only later bytes, so the first one is found right
    let not_digit = (x.wrapping_add(0x76 * ONES) | x) & (0x80 * ONES);
    ((not_digit.trailing_zeros() / 8) as usize, x)
}

/// The first `len` (1..=7) digit values of a [`digit_run`] are all 0.
#[inline(always)]
fn zeros(x: u64, len: usize) -> bool {
    x << (8 * (8 - len)) == 0
}

/// The length of the number at `data[at..]` that [`number_at`] takes
/// for a number field, or None where it takes none: the same texts, only
/// not converted (a field the consumer does not want). The common case is
/// read a word at a time as [`word_number`] reads it (at most 14 digits:
/// below 2^53); every other one is [`number_at`]'s.
#[inline(always)]
fn skip_number(data: &[u8], at: usize) -> Option<usize> {
    let slow = || number_at(data, at, FieldKind::Number { decimals: 0 }).map(|(_, len)| len);
    let b = &data[at..];
    let negative = b.first() == Some(&b'-');
    let int_start = usize::from(negative);
    let Some(w) = word_at(data, at + int_start) else {
        return slow();
    };
    let (int_digits, x) = digit_run(w);
    if int_digits == 0 || int_digits == 8 || (int_digits > 1 && b[int_start] == b'0') {
        return slow();
    }
    let mut zero = zeros(x, int_digits);
    let mut i = int_start + int_digits;
    if b.get(i) == Some(&b'.') {
        let Some(w) = word_at(data, at + i + 1) else {
            return slow();
        };
        let (n, x) = digit_run(w);
        if n == 0 || n == 8 {
            return slow();
        }
        zero &= zeros(x, n);
        i += 1 + n;
    }
    // as `Parsed::value`: no exponent, and no "-0"
    if matches!(b.get(i), Some(b'e' | b'E')) || (negative && zero) {
        return None;
    }
    Some(i)
}

/// The 8 bytes of `data` from `at`, the first in the low byte; fewer
/// near the end, zeros (not digits) in place of the bytes past it, read
/// as the last 8 bytes shifted; None when `data` is shorter than 8.
#[inline(always)]
fn word_at(data: &[u8], at: usize) -> Option<u64> {
    let le = |b: &[u8]| u64::from_le_bytes(b.try_into().expect("8 bytes"));
    if let Some(bytes) = data.get(at..at + 8) {
        return Some(le(bytes));
    }
    let n = data.len();
    if n < 8 || at > n {
        return None;
    }
    let missing = (at + 8 - n) as u32;
    Some(le(&data[n - 8..]).checked_shr(8 * missing).unwrap_or(0))
}

/// [`number_at`]'s reading of the common case a word at a time: at most
/// 7 integer digits and 7 decimals; None sends it to the byte loop.
#[inline(always)]
fn word_number(data: &[u8], at: usize) -> Option<Parsed> {
    let b = &data[at..];
    let negative = b.first() == Some(&b'-');
    let int_start = usize::from(negative);
    let (int_digits, int) = word_digits(word_at(data, at + int_start)?);
    if int_digits == 0 || int_digits == 8 || (int_digits > 1 && b[int_start] == b'0') {
        return None;
    }
    let mut i = int_start + int_digits;
    let (mut m, mut decimals) = (int, 0);
    if b.get(i) == Some(&b'.') {
        let (n, frac) = word_digits(word_at(data, at + i + 1)?);
        if n == 0 || n == 8 {
            return None;
        }
        m = int * POW10_U64[n] + frac;
        decimals = n;
        i += 1 + n;
    }
    Some(Parsed {
        negative,
        m,
        decimals,
        len: i,
    })
}

const POW10_U64: [u64; 8] = [1, 10, 100, 1_000, 10_000, 100_000, 1_000_000, 10_000_000];

impl Parsed {
    /// The value of the number read from `b`, or None for what the
    /// generic decoder decides.
    #[inline(always)]
    fn value(self, b: &[u8], kind: FieldKind) -> Option<(f64, usize)> {
        let Parsed {
            negative,
            m,
            decimals,
            len: i,
        } = self;
        // exponents, significands beyond 2^53 (not exact in an f64) and "-0"
        // (serde_json's -0.0) are the generic decoder's
        if matches!(b.get(i), Some(b'e' | b'E')) || m > 1 << 53 || (negative && m == 0) {
            return None;
        }
        let v = match kind {
            FieldKind::Number { .. } if decimals > 0 => {
                let x = m as f64 / POW10[decimals];
                if negative {
                    -x
                } else {
                    x
                }
            }
            // an integer text: serde_json's u64 / i64
            FieldKind::Number { .. } => (if negative { -(m as i64) } else { m as i64 }) as f64,
            FieldKind::Integer { min, max } if decimals == 0 => {
                let v = if negative { -(m as i64) } else { m as i64 };
                if v < min || v > max {
                    return None;
                }
                v as f64
            }
            _ => return None,
        };
        Some((v, i))
    }
}

/// The strict generic decoder: any valid JSON object, and the errors.
fn generic(fields: &[Field], data: &[u8], row: &mut [f64]) -> Result<(), String> {
    let mut de = serde_json::Deserializer::from_slice(data);
    RowSeed { fields, row }
        .deserialize(&mut de)
        .and_then(|()| de.end())
        .map_err(|e| {
            if e.is_data() {
                format!("message is invalid: {e}")
            } else {
                format!("message is not valid JSON: {e}")
            }
        })
}

struct RowSeed<'a> {
    fields: &'a [Field],
    row: &'a mut [f64],
}

impl<'de> DeserializeSeed<'de> for RowSeed<'_> {
    type Value = ();
    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de> Visitor<'de> for RowSeed<'_> {
    type Value = ();

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a JSON object")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        let mut seen = vec![false; self.fields.len()];
        while let Some(k) = map.next_key_seed(KeySeed {
            fields: self.fields,
        })? {
            let field = &self.fields[k];
            if seen[k] {
                return Err(de::Error::custom(format_args!(
                    "duplicate key `{}`",
                    field.name
                )));
            }
            seen[k] = true;
            self.row[k] = map.next_value_seed(ValueSeed { field })?;
        }
        if let Some(k) = seen.iter().position(|s| !s) {
            return Err(de::Error::custom(format_args!(
                "field {} missing",
                self.fields[k].name
            )));
        }
        Ok(())
    }
}

/// A key, resolved to its field's index.
struct KeySeed<'a> {
    fields: &'a [Field],
}

impl<'de> DeserializeSeed<'de> for KeySeed<'_> {
    type Value = usize;
    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<usize, D::Error> {
        d.deserialize_str(self)
    }
}

impl<'de> Visitor<'de> for KeySeed<'_> {
    type Value = usize;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a field name")
    }
    fn visit_str<E: de::Error>(self, key: &str) -> Result<usize, E> {
        self.fields
            .iter()
            .position(|f| f.name == key)
            .ok_or_else(|| {
                E::custom(format_args!(
                    "message has a field `{key}` the schema does not list"
                ))
            })
    }
}

/// One field's value.
struct ValueSeed<'a> {
    field: &'a Field,
}

impl<'de> DeserializeSeed<'de> for ValueSeed<'_> {
    type Value = f64;
    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<f64, D::Error> {
        match self.field.kind {
            FieldKind::Bool => d.deserialize_bool(self),
            _ => d.deserialize_any(self),
        }
    }
}

impl ValueSeed<'_> {
    /// An integer value checked against an integer field's range.
    fn integer<E: de::Error>(&self, v: i128) -> Result<f64, E> {
        match self.field.kind {
            FieldKind::Integer { min, max } => {
                if v < i128::from(min) || v > i128::from(max) {
                    Err(E::custom(format_args!(
                        "field {} is {v}, outside {min}..={max}",
                        self.field.name
                    )))
                } else {
                    Ok(v as f64)
                }
            }
            _ => Ok(v as f64),
        }
    }
}

impl<'de> Visitor<'de> for ValueSeed<'_> {
    type Value = f64;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        match self.field.kind {
            FieldKind::Number { .. } => {
                write!(f, "field {} to be a finite number", self.field.name)
            }
            FieldKind::Integer { .. } => write!(f, "field {} to be an integer", self.field.name),
            FieldKind::Bool => write!(f, "field {} to be a boolean", self.field.name),
        }
    }

    fn visit_bool<E: de::Error>(self, v: bool) -> Result<f64, E> {
        match self.field.kind {
            FieldKind::Bool => Ok(f64::from(u8::from(v))),
            _ => Err(E::invalid_type(de::Unexpected::Bool(v), &self)),
        }
    }

    fn visit_u64<E: de::Error>(self, v: u64) -> Result<f64, E> {
        self.integer(i128::from(v))
    }

    fn visit_i64<E: de::Error>(self, v: i64) -> Result<f64, E> {
        self.integer(i128::from(v))
    }

    fn visit_f64<E: de::Error>(self, v: f64) -> Result<f64, E> {
        match self.field.kind {
            FieldKind::Number { .. } if v.is_finite() => Ok(v),
            FieldKind::Number { .. } => Err(E::custom(format_args!(
                "field {} is {v}, not a finite number",
                self.field.name
            ))),
            _ => Err(E::invalid_type(de::Unexpected::Float(v), &self)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fields() -> Vec<Field> {
        vec![
            Field {
                name: "speed_rpm".into(),
                unit: "rpm".into(),
                kind: FieldKind::Number { decimals: 3 },
            },
            Field {
                name: "edges".into(),
                unit: "edges".into(),
                kind: FieldKind::Integer {
                    min: 0,
                    max: 1 << 31,
                },
            },
            Field {
                name: "brakes".into(),
                unit: "".into(),
                kind: FieldKind::Bool,
            },
        ]
    }

    fn decode(s: &str) -> Result<Vec<f64>, String> {
        let mut row = Vec::new();
        decode_row(&fields(), s.as_bytes(), &mut row).map(|()| row)
    }

    fn generic_row(s: &str) -> Result<Vec<f64>, String> {
        let mut row = vec![0.0; fields().len()];
        generic(&fields(), s.as_bytes(), &mut row).map(|()| row)
    }

    /// Messages the fast path leaves to serde_json.
    const NOT_CANONICAL: &[&str] = &[
        r#"{"edges":3,"speed_rpm":1,"brakes":true}"#,
        r#"{"speed_rpm": 1,"edges":3,"brakes":true}"#,
        r#"{"speed_rpm":1e2,"edges":3,"brakes":true}"#,
        r#"{"speed_rpm":01,"edges":3,"brakes":true}"#,
        r#"{"speed_rpm":-01.5,"edges":3,"brakes":true}"#,
        r#"{"speed_rpm":00.5,"edges":3,"brakes":true}"#,
        r#"{"speed_rpm":-.5,"edges":3,"brakes":true}"#,
        r#"{"speed_rpm":1.5e1,"edges":3,"brakes":true}"#,
        r#"{"speed_rpm":1.,"edges":3,"brakes":true}"#,
        r#"{"speed_rpm":1.2345678901234567,"edges":3,"brakes":true}"#,
        r#"{"speed_rpm":-0,"edges":1,"brakes":true}"#,
        r#"{"speed_rpm":-0.0,"edges":1,"brakes":true}"#,
        r#"{"speed_rpm":1,"edges":-1,"brakes":true}"#,
        r#"{"speed_rpm":1,"edges":1.5,"brakes":true}"#,
        r#"{"speed_rpm":1,"edges":1,"brakes":1}"#,
        r#"{"speed_rpm":1,"edges":1,"brakes":true} "#,
        r#"{"speed_rpm":1,"edges":1,"brakes":true,"x":0}"#,
    ];

    #[test]
    fn the_fast_path_takes_the_canonical_form_and_agrees_with_serde() {
        let f = fields();
        let dec = RowDecoder::new(&f);
        let mut row = vec![0.0; 3];
        for msg in [
            r#"{"speed_rpm":-12.5,"edges":3,"brakes":true}"#,
            r#"{"speed_rpm":0.001,"edges":0,"brakes":false}"#,
            r#"{"speed_rpm":0.000,"edges":2147483648,"brakes":false}"#,
            r#"{"speed_rpm":123456789012.345,"edges":1,"brakes":true}"#,
            r#"{"speed_rpm":7,"edges":1,"brakes":true}"#,
            r#"{"speed_rpm":9999999.9999999,"edges":12345678,"brakes":true}"#,
            r#"{"speed_rpm":-1234567.1234567,"edges":1234567,"brakes":true}"#,
            r#"{"speed_rpm":12345678.1234567,"edges":0,"brakes":true}"#,
            r#"{"speed_rpm":0.5,"edges":10000000,"brakes":false}"#,
        ] {
            assert!(dec.fast(msg.as_bytes(), &mut row).is_some(), "{msg}");
            let g = generic_row(msg).unwrap();
            assert_eq!(
                row.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                g.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                "{msg}"
            );
        }
        // not canonical: left to serde_json, which decides
        for msg in NOT_CANONICAL {
            assert!(dec.fast(msg.as_bytes(), &mut row).is_none(), "{msg}");
        }
    }

    proptest::proptest! {
        /// What the writer writes, the fast path reads to the bits serde_json gives.
        #[test]
        fn fast_path_matches_serde_on_written_numbers(d in 0u8..=9, m in -1.0e6f64..1.0e6, e in -9i32..3) {
            let v = m * 10f64.powi(e);
            let mut text = Vec::new();
            let kind = FieldKind::Number { decimals: d };
            super::super::push_fixed(&mut text, kind, d, v);
            let serde: f64 = serde_json::from_slice(&text).unwrap();
            // alone (read byte by byte) and followed by the rest of a
            // message (read a word at a time)
            let mut followed = text.clone();
            followed.extend_from_slice(b",\"edges\":1}");
            for t in [&text, &followed] {
                if let Some((fast, len)) = fast_number(t, kind) {
                    proptest::prop_assert_eq!(len, text.len());
                    proptest::prop_assert_eq!(fast.to_bits(), serde.to_bits());
                } else {
                    // only what the fast path leaves by design
                    proptest::prop_assert!(text.len() > 16 || text.starts_with(b"-0"), "{}", String::from_utf8_lossy(&text));
                }
            }
        }
    }

    /// Messages of every kind (with [`NOT_CANONICAL`]): canonical, other
    /// forms serde_json reads, and malformed ones; one a line.
    const MESSAGES: &str = r#"
{"speed_rpm":-12.5,"edges":3,"brakes":true}
{"speed_rpm":0.001,"edges":0,"brakes":false}
{"speed_rpm":123456789012.345,"edges":1,"brakes":true}
{"speed_rpm":-1234567.1234567,"edges":1234567,"brakes":true}
{"speed_rpm":12345678.1234567,"edges":0,"brakes":true}
{"speed_rpm":-0.000,"edges":1,"brakes":true}
{"speed_rpm":1,"speed_rpm":2,"edges":1,"brakes":true}
{"speed_rpm":"1","edges":1,"brakes":true}
{"speed_rpm":1e999,"edges":1,"brakes":true}
{"speed_rpm":1,"edges":1}
{"speed_rpm":1,"edges":1,"brakes":true} x
{"speed_rpm":1-2,"edges":1,"brakes":true}
{"speed_rpm":1.5.5,"edges":1,"brakes":true}
{"speed_rpm":99999999999999999999999,"edges":1,"brakes":true}
{"speed_rpm":1,"edges":1,"brakes":true
{"speed_rpm":
[1,2,3]
"#;

    /// A decoder that wants only some fields refuses what the full one
    /// refuses, with the same error, and reads the wanted ones the same.
    #[test]
    fn wanting_fewer_fields_checks_as_strictly() {
        let f = fields();
        let mut all = RowDecoder::new(&f);
        for wanted in [
            [false, false, false],
            [false, true, true],
            [true, false, false],
        ] {
            let mut some = RowDecoder::wanting(&f, wanted.to_vec());
            for msg in MESSAGES
                .lines()
                .skip(1)
                .chain(NOT_CANONICAL.iter().copied())
            {
                let (mut a, mut b) = (vec![7.0; 3], vec![7.0; 3]);
                let ra = all.decode_into(msg.as_bytes(), &mut a);
                let rb = some.decode_into(msg.as_bytes(), &mut b);
                assert_eq!(ra, rb, "{msg} wanting {wanted:?}");
                if ra.is_ok() {
                    for k in 0..3 {
                        let expected = if wanted[k] { a[k] } else { 0.0 };
                        assert_eq!(b[k].to_bits(), expected.to_bits(), "{msg} field {k}");
                    }
                }
            }
        }
    }

    /// Fields with digits in their names, for the template tests.
    fn template_fields() -> Vec<Field> {
        let mut f = fields();
        for (name, decimals) in [("x2", 2), ("a9_b", 4)] {
            f.push(Field {
                name: name.into(),
                unit: "".into(),
                kind: FieldKind::Number { decimals },
            });
        }
        f
    }

    /// A canonical message of [`template_fields`].
    fn canonical(v: [f64; 3], edges: u32, brakes: bool) -> Vec<u8> {
        let mut m = b"{\"speed_rpm\":".to_vec();
        super::super::push_fixed(&mut m, FieldKind::Number { decimals: 3 }, 3, v[0]);
        m.extend_from_slice(format!(",\"edges\":{edges},\"brakes\":{brakes},\"x2\":").as_bytes());
        super::super::push_fixed(&mut m, FieldKind::Number { decimals: 2 }, 2, v[1]);
        m.extend_from_slice(b",\"a9_b\":");
        super::super::push_fixed(&mut m, FieldKind::Number { decimals: 4 }, 4, v[2]);
        m.push(b'}');
        m
    }

    #[test]
    fn a_template_takes_new_digits_and_nothing_else() {
        let f = template_fields();
        let mut d = RowDecoder::wanting(&f, vec![true, false, true, false, false]);
        let mut row = vec![0.0; f.len()];
        d.decode_into(&canonical([12.5, -3.25, 7.0], 12, true), &mut row)
            .unwrap();
        assert!(d.shape.valid);
        let next = canonical([13.5, -4.25, 8.0], 13, true);
        assert!(d.by_shape(&next, &mut row).is_some());
        assert_eq!(row, vec![13.5, 0.0, 1.0, 0.0, 0.0]);
        // a digit of a key is no digit of a number
        let renamed = String::from_utf8(next.clone()).unwrap().replace("x2", "x3");
        assert!(d.by_shape(renamed.as_bytes(), &mut row).is_none());
        let e = d.decode_into(renamed.as_bytes(), &mut row).unwrap_err();
        assert!(e.contains("`x3` the schema does not list"), "{e}");
        // what digits decide: a leading zero, "-0"
        let mut lead = canonical([13.5, -4.25, 8.0], 13, true);
        let p = lead.windows(5).position(|w| w == b"13.50").unwrap();
        lead[p] = b'0';
        assert!(d.by_shape(&lead, &mut row).is_none());
        assert!(d.decode_into(&lead, &mut row).is_err());
        let mut minus_zero = canonical([13.5, -4.25, 8.0], 13, true);
        let p = minus_zero.windows(5).position(|w| w == b"-4.25").unwrap();
        minus_zero[p + 1..p + 5].copy_from_slice(b"0.00");
        assert!(d.by_shape(&minus_zero, &mut row).is_none());
        d.decode_into(&minus_zero, &mut row).unwrap();
        assert_eq!(row, vec![13.5, 0.0, 1.0, 0.0, 0.0]);
    }

    proptest::proptest! {
        /// A message read against the template of the one before (same
        /// length, one byte changed to anything of JSON's) is refused or
        /// read as a decoder without templates refuses or reads it.
        #[test]
        fn a_message_of_a_known_shape_reads_as_without_templates(
            v in proptest::array::uniform3(-20000.0f64..20000.0),
            edges in 0u32..20000,
            brakes: bool,
            at in 0usize..200,
            byte in proptest::sample::select(b"0123456789-.eE+x,:\" }{9".to_vec()),
            wanted in proptest::array::uniform5(proptest::bool::ANY),
        ) {
            let f = template_fields();
            let base = canonical(v, edges, brakes);
            let mut changed = base.clone();
            let at = at % changed.len();
            changed[at] = byte;
            let mut templated = RowDecoder::wanting(&f, wanted.to_vec());
            let mut row = vec![0.0; f.len()];
            templated.decode_into(&base, &mut row).unwrap();
            let mut plain = vec![0.0; f.len()];
            let expected = RowDecoder::new(&f).decode_into(&changed, &mut plain);
            let got = templated.decode_into(&changed, &mut row);
            proptest::prop_assert_eq!(&got, &expected, "{}", String::from_utf8_lossy(&changed));
            if got.is_ok() {
                for k in 0..f.len() {
                    let e = if wanted[k] { plain[k] } else { 0.0 };
                    proptest::prop_assert_eq!(row[k].to_bits(), e.to_bits(), "field {}", k);
                }
            }
        }
    }

    proptest::proptest! {
        /// Skipping a number takes exactly the texts reading it takes, to
        /// the same length: texts of number characters, alone, ending a
        /// message and inside one.
        #[test]
        fn skip_number_takes_what_number_at_takes(text in "[-0-9.eE]{0,22}", end in 0usize..3) {
            let mut data = b"{\"speed_rpm\":".to_vec();
            let at = data.len();
            data.extend_from_slice(text.as_bytes());
            data.extend_from_slice([&b""[..], b"}", b",\"edges\":1}"][end]);
            let kind = FieldKind::Number { decimals: 0 };
            let read = number_at(&data, at, kind).map(|(_, len)| len);
            proptest::prop_assert_eq!(skip_number(&data, at), read);
            proptest::prop_assert_eq!(skip_number(text.as_bytes(), 0), fast_number(text.as_bytes(), kind).map(|(_, len)| len));
        }

        /// A number that ends a message (read a word at a time from the
        /// message's last 8 bytes) reads as the byte loop reads it.
        #[test]
        fn a_number_ending_the_message_reads_as_alone(d in 0u8..=7, m in -1.0e6f64..1.0e6, e in -8i32..3) {
            let v = m * 10f64.powi(e);
            let mut text = Vec::new();
            super::super::push_fixed(&mut text, FieldKind::Number { decimals: d }, d, v);
            let mut data = b"{\"speed_rpm\":".to_vec();
            let at = data.len();
            data.extend_from_slice(&text);
            data.push(b'}');
            let kind = FieldKind::Number { decimals: d };
            let ended = number_at(&data, at, kind).map(|(v, len)| (v.to_bits(), len));
            let alone = fast_number(&text, kind).map(|(v, len)| (v.to_bits(), len));
            proptest::prop_assert_eq!(ended, alone);
        }
    }

    #[test]
    fn decodes_in_field_order_whatever_the_key_order() {
        assert_eq!(
            decode(r#"{"edges":3,"brakes":true,"speed_rpm":-12.5}"#).unwrap(),
            vec![-12.5, 3.0, 1.0]
        );
        assert_eq!(
            decode(r#"{"speed_rpm":7,"edges":0,"brakes":false}"#).unwrap(),
            vec![7.0, 0.0, 0.0]
        );
    }

    #[test]
    fn refuses_what_a_generic_map_would_let_through() {
        for (msg, what) in [
            (
                r#"{"speed_rpm":1,"speed_rpm":2,"edges":1,"brakes":true}"#,
                "duplicate key `speed_rpm`",
            ),
            (
                r#"{"speed_rpm":1,"edges":-1,"brakes":true}"#,
                "outside 0..=",
            ),
            (r#"{"speed_rpm":1,"edges":1.5,"brakes":true}"#, "integer"),
            (r#"{"speed_rpm":1,"edges":1e3,"brakes":true}"#, "integer"),
            (
                r#"{"speed_rpm":1,"edges":99999999999999999999999,"brakes":true}"#,
                "integer",
            ),
            (r#"{"speed_rpm":1,"edges":1,"brakes":1}"#, "boolean"),
            (
                r#"{"speed_rpm":"1","edges":1,"brakes":true}"#,
                "finite number",
            ),
            (
                r#"{"speed_rpm":null,"edges":1,"brakes":true}"#,
                "finite number",
            ),
            (r#"{"speed_rpm":1e999,"edges":1,"brakes":true}"#, "JSON"),
            (r#"{"speed_rpm":1,"edges":1}"#, "field brakes missing"),
            (
                r#"{"speed_rpm":1,"edges":1,"brakes":true,"x":0}"#,
                "field `x` the schema does not list",
            ),
            (
                r#"{"speed_rpm":1,"edges":1,"brakes":true} x"#,
                "not valid JSON",
            ),
            (r#"[1,2,3]"#, "a JSON object"),
        ] {
            let e = decode(msg).expect_err(msg);
            assert!(e.contains(what), "{msg}: {e}");
        }
    }
}
