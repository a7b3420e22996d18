//! Byte-level mutations, shared by every target: bit flips, byte sets,
//! inserted and deleted runs, interesting integers at random offsets,
//! copies within the input, truncation and splices with another seed.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::casefile::MAX_INPUT;

/// The fuzzer's random source: deterministic per (seed, case).
pub type FuzzRng = ChaCha8Rng;

/// Integers that find edge cases: zero, ±1, powers of two and their
/// neighbours, the limits of every width.
pub const INTERESTING: [u64; 24] = [
    0,
    1,
    2,
    0x7f,
    0x80,
    0xff,
    0x100,
    0x7fff,
    0x8000,
    0xffff,
    0x1_0000,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_ffff,
    0x1_0000_0000,
    0x20_0000_0000,
    0x7fff_ffff_ffff_ffff,
    0x8000_0000_0000_0000,
    u64::MAX,
    u64::MAX - 1,
    1 << 30,
    0x3fff_ffff,
    1 << 40,
    1 << 62,
];

/// An interesting integer, sometimes nudged by a small amount.
pub fn interesting(rng: &mut FuzzRng) -> u64 {
    let v = INTERESTING[rng.random_range(0..INTERESTING.len())];
    match rng.random_range(0..4) {
        0 => v.wrapping_add(rng.random_range(1..16)),
        1 => v.wrapping_sub(rng.random_range(1..16)),
        _ => v,
    }
}

/// Numbers as text, for text formats.
pub const INTERESTING_TEXT: [&str; 22] = [
    "0",
    "-0",
    "-1",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e308",
    "1e309",
    "-1e309",
    "4.9e-324",
    "2147483647",
    "2147483648",
    "-2147483649",
    "4294967296",
    "9223372036854775807",
    "9223372036854775808",
    "-9223372036854775809",
    "18446744073709551616",
    "0.5",
    "1e-9",
    "",
];

/// A random position in `len` bytes (0 when empty).
fn at(rng: &mut FuzzRng, len: usize) -> usize {
    if len == 0 {
        0
    } else {
        rng.random_range(0..len)
    }
}

/// One random byte-level mutation of `data`; `other` is another seed for
/// splices.
pub fn mutate_bytes(data: &mut Vec<u8>, other: &[u8], rng: &mut FuzzRng) {
    let len = data.len();
    match rng.random_range(0..12) {
        0 if len > 0 => {
            let i = at(rng, len);
            data[i] ^= 1 << rng.random_range(0..8);
        }
        1 if len > 0 => {
            let i = at(rng, len);
            data[i] = rng.random();
        }
        2 if len > 0 => {
            let i = at(rng, len);
            data[i] = [
                0, 0xff, 0x7f, 0x80, b'0', b'9', b'-', b'.', b'"', b'[', b'{', b'\n',
            ][rng.random_range(0..12)];
        }
        3 => {
            let i = at(rng, len + 1);
            let n = rng.random_range(1..64);
            let b: u8 = rng.random();
            let run: Vec<u8> = (0..n)
                .map(|_| {
                    if rng.random_bool(0.5) {
                        b
                    } else {
                        rng.random()
                    }
                })
                .collect();
            data.splice(i..i, run);
        }
        4 if len > 0 => {
            let i = at(rng, len);
            let n = rng.random_range(1..=(len - i).min(256));
            data.drain(i..i + n);
        }
        5 | 6 => {
            let width = [1usize, 2, 4, 8][rng.random_range(0..4)];
            if len >= width {
                let i = at(rng, len - width + 1);
                let v = interesting(rng);
                let bytes = if rng.random_bool(0.8) {
                    v.to_le_bytes()
                } else {
                    (v << (64 - 8 * width as u32).min(63)).to_be_bytes()
                };
                data[i..i + width].copy_from_slice(&bytes[..width]);
            }
        }
        7 if len > 1 => {
            // copy a run within the input
            let from = at(rng, len);
            let n = rng.random_range(1..=(len - from).min(512));
            let run = data[from..from + n].to_vec();
            let to = at(rng, len + 1);
            if rng.random_bool(0.5) {
                data.splice(to..to, run);
            } else {
                let end = (to + n).min(len);
                data.splice(to..end, run);
            }
        }
        8 if len > 0 => data.truncate(at(rng, len)),
        9 if !other.is_empty() => {
            // splice: a prefix of this, a suffix of the other
            let cut = at(rng, len + 1);
            let from = at(rng, other.len());
            data.truncate(cut);
            data.extend_from_slice(&other[from..]);
        }
        10 => {
            let i = at(rng, len + 1);
            let t = INTERESTING_TEXT[rng.random_range(0..INTERESTING_TEXT.len())];
            data.splice(i..i, t.bytes());
        }
        _ if len > 0 => {
            // arithmetic on a byte
            let i = at(rng, len);
            let d: i8 = rng.random_range(-35..=35);
            data[i] = data[i].wrapping_add(d as u8);
        }
        _ => data.push(rng.random()),
    }
    data.truncate(MAX_INPUT);
}

/// `n` stacked byte-level mutations (n from 1 to 8, mostly small).
pub fn havoc(data: &mut Vec<u8>, other: &[u8], rng: &mut FuzzRng) {
    let n = 1 << rng.random_range(0..4);
    for _ in 0..rng.random_range(1..=n) {
        mutate_bytes(data, other, rng);
    }
}

/// Replaces one number in text (a run of digits, signs, dots and
/// exponents) with an interesting one; false when the text has none.
pub fn replace_number(text: &mut Vec<u8>, rng: &mut FuzzRng) -> bool {
    let is_num = |b: u8| b.is_ascii_digit() || matches!(b, b'-' | b'+' | b'.' | b'e' | b'E');
    let starts: Vec<usize> = (0..text.len())
        .filter(|&i| text[i].is_ascii_digit() && (i == 0 || !is_num(text[i - 1])))
        .collect();
    if starts.is_empty() {
        return false;
    }
    let mut s = starts[rng.random_range(0..starts.len())];
    if s > 0 && text[s - 1] == b'-' {
        s -= 1;
    }
    let mut e = s + 1;
    while e < text.len() && is_num(text[e]) {
        e += 1;
    }
    let t = INTERESTING_TEXT[rng.random_range(0..INTERESTING_TEXT.len())];
    text.splice(s..e, t.bytes());
    true
}
