//! The golden trace file (`.dbtrace`) as parts, for structure-aware
//! mutation: magic, header length, JSON header, zstd columns, XXH3-64
//! checksum (what schema 4 writes). Mutations edit the JSON header (numbers to huge or negative
//! values, strings, dropped or repeated keys and fields) or a column's
//! decompressed values, then fix the trailing checksum so that they reach
//! past it.

use drivebench::golden::trace_file::xxh3;
use rand::Rng;
use serde_json::Value;

use crate::mutate::{havoc, interesting, FuzzRng};

const MAGIC: &[u8; 8] = b"DBTRACE1";

/// A trace file's parts.
#[derive(Debug, Clone, PartialEq)]
pub struct Golden {
    pub header: Vec<u8>,
    /// Overrides the header length written.
    pub header_len: Option<u32>,
    pub columns: Vec<Vec<u8>>,
}

impl Golden {
    pub fn parse(b: &[u8]) -> Option<Golden> {
        if b.len() < 20 || &b[..8] != MAGIC {
            return None;
        }
        let body = &b[..b.len() - 8];
        let mut at = 8usize;
        let mut take = |n: usize| -> Option<&[u8]> {
            let s = body.get(at..at.checked_add(n)?)?;
            at += n;
            Some(s)
        };
        let len = u32::from_le_bytes(take(4)?.try_into().ok()?) as usize;
        let header = take(len)?.to_vec();
        let mut columns = Vec::new();
        while let Some(l) = take(4) {
            let n = u32::from_le_bytes(l.try_into().ok()?) as usize;
            columns.push(take(n)?.to_vec());
        }
        Some(Golden {
            header,
            header_len: None,
            columns,
        })
    }

    /// The bytes, with a checksum that matches them.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = MAGIC.to_vec();
        let len = self.header_len.unwrap_or(self.header.len() as u32);
        out.extend_from_slice(&len.to_le_bytes());
        out.extend_from_slice(&self.header);
        for c in &self.columns {
            out.extend_from_slice(&(c.len() as u32).to_le_bytes());
            out.extend_from_slice(c);
        }
        with_checksum(out)
    }
}

/// `body` with its XXH3-64 appended.
pub fn with_checksum(mut body: Vec<u8>) -> Vec<u8> {
    let h = xxh3(&body);
    body.extend_from_slice(&h.to_le_bytes());
    body
}

/// A JSON number that breaks assumptions: huge, negative, fractional.
fn wild_number(rng: &mut FuzzRng) -> Value {
    match rng.random_range(0..5) {
        0 => Value::from(interesting(rng)),
        1 => Value::from((interesting(rng) as i64).wrapping_abs().wrapping_neg()),
        2 => Value::from(rng.random_range(0..100u64)),
        3 => serde_json::Number::from_f64([0.5, -1.5, 1e300, -0.0][rng.random_range(0..4)])
            .map_or(Value::Null, Value::Number),
        _ => Value::from(u32::MAX as u64 + 1),
    }
}

/// Strings the header readers parse: Q formats and hashes.
const WILD_STRINGS: [&str; 12] = [
    "",
    "I14Q18",
    "I0Q32",
    "I1Q31",
    "Q31",
    "I32Q0",
    "I-1Q33",
    "count",
    "flag",
    "0000000000000000",
    "zzzzzzzzzzzzzzzz",
    "\u{0}",
];

/// Every value in the tree, as JSON pointers.
fn pointers(v: &Value, at: String, out: &mut Vec<String>) {
    out.push(at.clone());
    match v {
        Value::Object(m) => m
            .iter()
            .for_each(|(k, x)| pointers(x, format!("{at}/{k}"), out)),
        Value::Array(a) => a
            .iter()
            .enumerate()
            .for_each(|(i, x)| pointers(x, format!("{at}/{i}"), out)),
        _ => {}
    }
}

/// One typed edit of the JSON header.
fn mutate_json(v: &mut Value, rng: &mut FuzzRng) {
    let mut all = Vec::new();
    pointers(v, String::new(), &mut all);
    let at = &all[rng.random_range(0..all.len())];
    let Some(x) = v.pointer_mut(at) else { return };
    match x {
        Value::Array(a) if !a.is_empty() => {
            let i = rng.random_range(0..a.len());
            match rng.random_range(0..3) {
                0 => {
                    a.remove(i);
                }
                1 => a.push(a[i].clone()),
                _ => a.truncate(i),
            }
        }
        Value::Object(m) if !m.is_empty() && rng.random_bool(0.5) => {
            let k = m
                .keys()
                .nth(rng.random_range(0..m.len()))
                .cloned()
                .unwrap_or_default();
            if rng.random_bool(0.7) {
                m.remove(&k);
            } else {
                m.insert(format!("{k}_"), Value::Null);
            }
        }
        _ => {
            *x = match rng.random_range(0..6) {
                0..=2 => wild_number(rng),
                3 => Value::from(WILD_STRINGS[rng.random_range(0..WILD_STRINGS.len())]),
                4 => Value::Null,
                _ => Value::Array(vec![]),
            }
        }
    }
}

/// One structure-aware mutation; `None` unless `bytes` parses as parts.
pub fn mutate(bytes: &[u8], other: &[u8], rng: &mut FuzzRng) -> Option<Vec<u8>> {
    let mut g = Golden::parse(bytes)?;
    match rng.random_range(0..10) {
        0..=4 => {
            let mut v: Value = serde_json::from_slice(&g.header).ok()?;
            for _ in 0..rng.random_range(1..=2) {
                mutate_json(&mut v, rng);
            }
            g.header = serde_json::to_vec(&v).ok()?;
        }
        5 => havoc(&mut g.header, other, rng),
        6 if !g.columns.is_empty() => {
            // a column's delta-encoded values
            let i = rng.random_range(0..g.columns.len());
            let mut raw = zstd::stream::decode_all(g.columns[i].as_slice()).ok()?;
            havoc(&mut raw, other, rng);
            g.columns[i] = zstd::bulk::compress(&raw, 1).ok()?;
        }
        7 if !g.columns.is_empty() => {
            let i = rng.random_range(0..g.columns.len());
            match rng.random_range(0..3) {
                0 => {
                    g.columns.remove(i);
                }
                1 => g.columns.push(g.columns[i].clone()),
                _ => havoc(&mut g.columns[i], other, rng),
            }
        }
        8 => g.header_len = Some(interesting(rng) as u32),
        _ => {
            // the frame count against the columns
            let mut v: Value = serde_json::from_slice(&g.header).ok()?;
            if let Some(f) = v.get_mut("frames") {
                *f = wild_number(rng);
            }
            g.header = serde_json::to_vec(&v).ok()?;
        }
    }
    Some(g.to_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn rewrites_a_trace_byte_for_byte_and_keeps_the_checksum_right() {
        let root = crate::targets::repo_root();
        let seeds = crate::seeds::Seeds::load("golden", &root).unwrap().small;
        let mut rng = FuzzRng::seed_from_u64(7);
        for seed in &seeds {
            assert!(Golden::parse(seed).unwrap().to_bytes() == *seed);
            for _ in 0..50 {
                let m = mutate(seed, seed, &mut rng).unwrap();
                let e = crate::targets::run("golden", &m).err().unwrap_or_default();
                assert!(!e.contains("checksum"), "{e}");
            }
        }
    }
}
