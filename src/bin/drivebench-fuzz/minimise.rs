//! Delta debugging of a crashing input: remove ever smaller pieces while
//! the crash stays the same. For MCAP, whole records first (inside chunks,
//! then the data and summary sections), rewritten with fixed CRCs and
//! indexes; for golden traces, bytes with the checksum recomputed; then
//! plain bytes.

use crate::golden_model::{with_checksum, Golden};
use crate::mcap_model::{parse_records, write_records, Chunk, Mcap};

/// Whether a candidate still crashes the same way.
pub type Fails<'a> = dyn FnMut(&[u8]) -> bool + 'a;

/// Counts the candidates tried against a budget of tries and time.
struct Budget {
    left: usize,
    until: std::time::Instant,
}

/// Longest a minimisation may take, s.
const MINIMISE_SECONDS: u64 = 30;

/// `items` reduced: pieces of halving size removed while `build` of the
/// rest still fails.
fn ddmin<T: Clone>(
    mut cur: Vec<T>,
    build: &dyn Fn(&[T]) -> Vec<u8>,
    fails: &mut Fails,
    budget: &mut Budget,
) -> Vec<T> {
    let mut n = (cur.len() / 2).max(1);
    loop {
        let mut progress = false;
        let mut i = 0;
        while i < cur.len() {
            if budget.left == 0 || std::time::Instant::now() > budget.until {
                return cur;
            }
            budget.left -= 1;
            let cand: Vec<T> = cur[..i]
                .iter()
                .chain(&cur[(i + n).min(cur.len())..])
                .cloned()
                .collect();
            if fails(&build(&cand)) {
                cur = cand;
                progress = true;
            } else {
                i += n;
            }
        }
        if !progress {
            if n == 1 {
                return cur;
            }
            n /= 2;
        }
    }
}

/// One part of `m` (records or raw bytes, chosen by `part`) reduced.
fn reduce_section<T: Clone>(
    m: &mut Mcap,
    part: fn(&mut Mcap) -> &mut Vec<T>,
    fails: &mut Fails,
    budget: &mut Budget,
) {
    let items = part(m).clone();
    let build = |v: &[T]| {
        let mut mm = m.clone();
        *part(&mut mm) = v.to_vec();
        mm.to_bytes()
    };
    let kept = ddmin(items, &build, fails, budget);
    *part(m) = kept;
}

/// MCAP records removed: inside each chunk, then in the data and summary
/// sections.
fn reduce_mcap(input: Vec<u8>, fails: &mut Fails, budget: &mut Budget) -> Vec<u8> {
    let Some(mut m) = Mcap::parse(&input) else {
        return input;
    };
    for k in 0..m.data.len() {
        let Some(chunk) = Chunk::parse(&m.data[k].body) else {
            continue;
        };
        let Some(inner) = chunk.contents().as_deref().and_then(parse_records) else {
            continue;
        };
        let with = |recs: &[crate::mcap_model::Record]| {
            let mut c = chunk.clone();
            let mut raw = Vec::new();
            write_records(&mut raw, recs);
            c.set_contents(&raw, 19);
            let mut mm = m.clone();
            mm.data[k].body = c.to_bytes();
            mm.to_bytes()
        };
        let kept = ddmin(inner, &with, fails, budget);
        let bytes = with(&kept);
        if let Some(reduced) = Mcap::parse(&bytes) {
            m = reduced;
        }
    }
    reduce_section(&mut m, |m| &mut m.data, fails, budget);
    reduce_section(&mut m, |m| &mut m.summary, fails, budget);
    // the bytes of a section whose records do not parse
    if m.summary_raw.is_some() {
        reduce_section(
            &mut m,
            |m| m.summary_raw.as_mut().expect("raw"),
            fails,
            budget,
        );
    }
    if m.data_raw.is_some() {
        reduce_section(&mut m, |m| m.data_raw.as_mut().expect("raw"), fails, budget);
    }
    m.to_bytes()
}

/// Golden trace parts removed: header fields (JSON array elements), then
/// columns, rewritten with a matching checksum.
fn reduce_golden(input: Vec<u8>, fails: &mut Fails, budget: &mut Budget) -> Vec<u8> {
    let Some(mut g) = Golden::parse(&input) else {
        return input;
    };
    if let Ok(header) = serde_json::from_slice::<serde_json::Value>(&g.header) {
        if let Some(fields) = header.get("fields").and_then(|f| f.as_array()).cloned() {
            let with = |f: &[serde_json::Value]| {
                let mut h = header.clone();
                h["fields"] = serde_json::Value::Array(f.to_vec());
                let mut gg = g.clone();
                gg.header = serde_json::to_vec(&h).unwrap_or_default();
                gg.to_bytes()
            };
            let kept = ddmin(fields, &with, fails, budget);
            if let Some(reduced) = Golden::parse(&with(&kept)) {
                g = reduced;
            }
        }
    }
    let columns = ddmin(
        g.columns.clone(),
        &|c| {
            Golden {
                columns: c.to_vec(),
                ..g.clone()
            }
            .to_bytes()
        },
        fails,
        budget,
    );
    Golden { columns, ..g }.to_bytes()
}

/// A minimal input that still fails like `input`, trying at most `tries`
/// candidates.
pub fn minimise(target: &str, input: &[u8], fails: &mut Fails, tries: usize) -> Vec<u8> {
    let mut budget = Budget {
        left: tries,
        until: std::time::Instant::now() + std::time::Duration::from_secs(MINIMISE_SECONDS),
    };
    let mut cur = input.to_vec();
    match target {
        "mcap" => cur = reduce_mcap(cur, fails, &mut budget),
        "golden" if cur.len() > 8 => {
            cur = reduce_golden(cur, fails, &mut budget);
            let body = cur[..cur.len() - 8].to_vec();
            let fixed = |b: &[u8]| with_checksum(b.to_vec());
            if fails(&fixed(&body)) {
                cur = fixed(&ddmin(body, &fixed, fails, &mut budget));
            }
        }
        _ => {}
    }
    ddmin(cur, &|b| b.to_vec(), fails, &mut budget)
}
