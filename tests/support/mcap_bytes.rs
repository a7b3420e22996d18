//! Byte-level edits of an MCAP file for the integrity tests: find the
//! top-level records, overwrite a field, and recompute the outer CRCs so an
//! edit reaches the checks behind them. Shared by `tests/library/recording.rs` and
//! `tests/bad_input.rs` (`#[path]`-included).

#![allow(dead_code)]

/// The top-level records of an MCAP file: (opcode, offset of the opcode,
/// offset past the record). Stops at a length that runs past the end.
pub fn top_records(b: &[u8]) -> Vec<(u8, usize, usize)> {
    let mut out = Vec::new();
    let mut at = 8;
    while at + 9 <= b.len().saturating_sub(8) {
        let len = u64::from_le_bytes(b[at + 1..at + 9].try_into().unwrap());
        let end = (at + 9).saturating_add(usize::try_from(len).unwrap_or(usize::MAX));
        out.push((b[at], at, end));
        at = end;
    }
    out
}

/// The offset of the first top-level record with `opcode`.
pub fn first(b: &[u8], opcode: u8) -> usize {
    top_records(b)
        .into_iter()
        .find(|r| r.0 == opcode)
        .expect("record present")
        .1
}

/// Recomputes the data-section CRC (DataEnd) and the summary CRC (Footer).
pub fn refresh_crcs(b: &mut [u8]) {
    let footer = b.len() - 8 - 29;
    let start = u64::from_le_bytes(b[footer + 9..footer + 17].try_into().unwrap()) as usize;
    let data_end = start - 13; // DataEnd closes the data section
    let crc = crc32fast::hash(&b[..data_end]);
    b[data_end + 9..data_end + 13].copy_from_slice(&crc.to_le_bytes());
    let crc = crc32fast::hash(&b[start..footer + 25]);
    b[footer + 25..footer + 29].copy_from_slice(&crc.to_le_bytes());
}

/// Overwrites the little-endian u64 at `at`.
pub fn put_u64(b: &mut [u8], at: usize, v: u64) {
    b[at..at + 8].copy_from_slice(&v.to_le_bytes());
}
