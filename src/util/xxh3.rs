//! XXH3-64 (seed 0, the default secret) fed piece by piece, its long
//! inputs' stripes accumulated eight 64-bit lanes at a time in two AVX2
//! registers where the host has AVX2 (`XXH3_accumulate_512_avx2` of the
//! `xxhash` reference; the crate the bench links is compiled for plain
//! x86-64 and runs its SSE2 loop, 0.67 instructions a byte of a replay's
//! trace). The value is `xxhash_rust::xxh3::xxh3_64` of the pieces one
//! after the other, bit for bit (tested against it at every cut): an input
//! of at most 240 bytes is held and hashed by it at the end, a longer one
//! is the reference's long hash (stripes of 64 bytes, blocks of 16 stripes
//! with a scramble after each, the last stripe on the secret's end, the
//! lanes merged with the length).

/// The reference's default secret, `kSecret` (192 bytes).
const SECRET: [u8; 192] = [
    0xb8, 0xfe, 0x6c, 0x39, 0x23, 0xa4, 0x4b, 0xbe, 0x7c, 0x01, 0x81, 0x2c, 0xf7, 0x21, 0xad, 0x1c,
    0xde, 0xd4, 0x6d, 0xe9, 0x83, 0x90, 0x97, 0xdb, 0x72, 0x40, 0xa4, 0xa4, 0xb7, 0xb3, 0x67, 0x1f,
    0xcb, 0x79, 0xe6, 0x4e, 0xcc, 0xc0, 0xe5, 0x78, 0x82, 0x5a, 0xd0, 0x7d, 0xcc, 0xff, 0x72, 0x21,
    0xb8, 0x08, 0x46, 0x74, 0xf7, 0x43, 0x24, 0x8e, 0xe0, 0x35, 0x90, 0xe6, 0x81, 0x3a, 0x26, 0x4c,
    0x3c, 0x28, 0x52, 0xbb, 0x91, 0xc3, 0x00, 0xcb, 0x88, 0xd0, 0x65, 0x8b, 0x1b, 0x53, 0x2e, 0xa3,
    0x71, 0x64, 0x48, 0x97, 0xa2, 0x0d, 0xf9, 0x4e, 0x38, 0x19, 0xef, 0x46, 0xa9, 0xde, 0xac, 0xd8,
    0xa8, 0xfa, 0x76, 0x3f, 0xe3, 0x9c, 0x34, 0x3f, 0xf9, 0xdc, 0xbb, 0xc7, 0xc7, 0x0b, 0x4f, 0x1d,
    0x8a, 0x51, 0xe0, 0x4b, 0xcd, 0xb4, 0x59, 0x31, 0xc8, 0x9f, 0x7e, 0xc9, 0xd9, 0x78, 0x73, 0x64,
    0xea, 0xc5, 0xac, 0x83, 0x34, 0xd3, 0xeb, 0xc3, 0xc5, 0x81, 0xa0, 0xff, 0xfa, 0x13, 0x63, 0xeb,
    0x17, 0x0d, 0xdd, 0x51, 0xb7, 0xf0, 0xda, 0x49, 0xd3, 0x16, 0x55, 0x26, 0x29, 0xd4, 0x68, 0x9e,
    0x2b, 0x16, 0xbe, 0x58, 0x7d, 0x47, 0xa1, 0xfc, 0x8f, 0xf8, 0xb8, 0xd1, 0x7a, 0xd0, 0x31, 0xce,
    0x45, 0xcb, 0x3a, 0x8f, 0x95, 0x16, 0x04, 0x28, 0xaf, 0xd7, 0xfb, 0xca, 0xbb, 0x4b, 0x40, 0x7e,
];

use super::avx2;

const STRIPE: usize = 64;
const STRIPES_PER_BLOCK: usize = (SECRET.len() - STRIPE) / 8;
/// The bytes held before any stripe is taken: more than the 240 of a short
/// input, a whole number of stripes.
const HELD: usize = 256;
/// The last stripe's secret: 7 bytes before the scramble's.
const LAST_STRIPE_SECRET: usize = SECRET.len() - STRIPE - 7;
const MERGE_SECRET: usize = 11;

const PRIME32_1: u64 = 0x9E37_79B1;
const PRIME32_2: u64 = 0x85EB_CA77;
const PRIME32_3: u64 = 0xC2B2_AE3D;
const PRIME64_1: u64 = 0x9E37_79B1_85EB_CA87;
const PRIME64_2: u64 = 0xC2B2_AE3D_27D4_EB4F;
const PRIME64_3: u64 = 0x1656_67B1_9E37_79F9;
const PRIME64_4: u64 = 0x85EB_CA77_C2B2_AE63;
const PRIME64_5: u64 = 0x27D4_EB2F_1656_67C5;

#[inline(always)]
fn le64(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

/// One stripe into the lanes, on the secret from `key`.
#[inline(always)]
fn accumulate(acc: &mut [u64; 8], stripe: &[u8], key: usize) {
    for i in 0..8 {
        let v = le64(stripe, 8 * i);
        let k = v ^ le64(&SECRET, key + 8 * i);
        acc[i ^ 1] = acc[i ^ 1].wrapping_add(v);
        acc[i] = acc[i].wrapping_add((k & 0xFFFF_FFFF).wrapping_mul(k >> 32));
    }
}

/// The scramble after each block of stripes.
#[inline(always)]
fn scramble(acc: &mut [u64; 8]) {
    for (i, a) in acc.iter_mut().enumerate() {
        let key = le64(&SECRET, SECRET.len() - STRIPE + 8 * i);
        *a = ((*a ^ (*a >> 47)) ^ key).wrapping_mul(PRIME32_1);
    }
}

/// XXH3-64 of everything written, piece by piece ([`Stream::write`]).
#[derive(Clone)]
pub struct Stream {
    acc: [u64; 8],
    /// Stripes taken in the block now filling.
    in_block: usize,
    total: u64,
    /// The bytes not yet taken (at least one once any stripe is taken:
    /// the last stripe is the input's last 64 bytes).
    held: [u8; HELD],
    held_len: usize,
    /// The last stripe taken, for a last stripe that reaches back into it.
    last: [u8; STRIPE],
    avx2: bool,
}

impl Default for Stream {
    fn default() -> Stream {
        Stream {
            acc: [
                PRIME32_3, PRIME64_1, PRIME64_2, PRIME64_3, PRIME64_4, PRIME32_2, PRIME64_5,
                PRIME32_1,
            ],
            in_block: 0,
            total: 0,
            held: [0; HELD],
            held_len: 0,
            last: [0; STRIPE],
            avx2: avx2(),
        }
    }
}

impl Stream {
    /// The stripes of `data` (whole stripes) into the lanes, a scramble
    /// after each block's last.
    fn stripes(&mut self, data: &[u8]) {
        debug_assert_eq!(data.len() % STRIPE, 0);
        if data.is_empty() {
            return;
        }
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: the host has AVX2
            unsafe { stripes_avx2(&mut self.acc, &mut self.in_block, data) };
            self.last.copy_from_slice(&data[data.len() - STRIPE..]);
            return;
        }
        for stripe in data.chunks_exact(STRIPE) {
            accumulate(&mut self.acc, stripe, 8 * self.in_block);
            self.in_block += 1;
            if self.in_block == STRIPES_PER_BLOCK {
                scramble(&mut self.acc);
                self.in_block = 0;
            }
        }
        self.last.copy_from_slice(&data[data.len() - STRIPE..]);
    }

    /// `bytes`, after what was written before.
    pub fn write(&mut self, mut bytes: &[u8]) {
        self.total += bytes.len() as u64;
        if self.held_len + bytes.len() <= HELD {
            self.held[self.held_len..self.held_len + bytes.len()].copy_from_slice(bytes);
            self.held_len += bytes.len();
            return;
        }
        // more follows what is held: its stripes can be taken
        if self.held_len > 0 {
            let fill = HELD - self.held_len;
            self.held[self.held_len..].copy_from_slice(&bytes[..fill]);
            bytes = &bytes[fill..];
            let held = self.held;
            self.stripes(&held);
            self.held_len = 0;
        }
        // every stripe before the last byte, the rest held
        let n = (bytes.len() - 1) / STRIPE * STRIPE;
        self.stripes(&bytes[..n]);
        let rest = &bytes[n..];
        self.held[..rest.len()].copy_from_slice(rest);
        self.held_len = rest.len();
    }

    /// The hash of everything written.
    pub fn value(&self) -> u64 {
        if self.total <= 240 {
            return xxhash_rust::xxh3::xxh3_64(&self.held[..self.held_len]);
        }
        let mut s = self.clone();
        let held = &self.held[..self.held_len];
        let n = (held.len() - 1) / STRIPE * STRIPE;
        s.stripes(&held[..n]);
        let mut last = [0u8; STRIPE];
        if held.len() >= STRIPE {
            last.copy_from_slice(&held[held.len() - STRIPE..]);
        } else {
            let back = STRIPE - held.len();
            last[..back].copy_from_slice(&self.last[held.len()..]);
            last[back..].copy_from_slice(held);
        }
        accumulate(&mut s.acc, &last, LAST_STRIPE_SECRET);
        let mut h = self.total.wrapping_mul(PRIME64_1);
        for i in 0..4 {
            let a = s.acc[2 * i] ^ le64(&SECRET, MERGE_SECRET + 16 * i);
            let b = s.acc[2 * i + 1] ^ le64(&SECRET, MERGE_SECRET + 16 * i + 8);
            let p = a as u128 * b as u128;
            h = h.wrapping_add(p as u64 ^ (p >> 64) as u64);
        }
        h ^= h >> 37;
        h = h.wrapping_mul(0x1656_6791_9E37_79F9);
        h ^ (h >> 32)
    }
}

/// [`Stream::stripes`] on AVX2: each stripe's eight lanes in two
/// registers, the reference's `XXH3_accumulate_512_avx2`; the lanes held
/// in registers over the stripes, stored for each scramble.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn stripes_avx2(acc: &mut [u64; 8], in_block: &mut usize, data: &[u8]) {
    use core::arch::x86_64::*;
    let n = data.len() / STRIPE;
    let (input, secret) = (data.as_ptr(), SECRET.as_ptr());
    // SAFETY: every load below reads 32 bytes inside `acc`, a stripe of
    // `data` (`s < n`) or the secret (`8 * in_block + 64 <= 192`)
    unsafe {
        let mut lanes = load_lanes(acc);
        for s in 0..n {
            let stripe = input.add(STRIPE * s).cast::<__m256i>();
            let key = secret.add(8 * *in_block).cast::<__m256i>();
            for (l, lane) in lanes.iter_mut().enumerate() {
                let v = _mm256_loadu_si256(stripe.add(l));
                let k = _mm256_xor_si256(v, _mm256_loadu_si256(key.add(l)));
                // each lane's high half beside its low half
                let k_hi = _mm256_shuffle_epi32(k, 0b00_11_00_01);
                let product = _mm256_mul_epu32(k, k_hi);
                // the lanes' data swapped in pairs (i ^ 1)
                let swapped = _mm256_shuffle_epi32(v, 0b01_00_11_10);
                *lane = _mm256_add_epi64(product, _mm256_add_epi64(*lane, swapped));
            }
            *in_block += 1;
            if *in_block == STRIPES_PER_BLOCK {
                store(acc, &lanes);
                scramble(acc);
                lanes = load_lanes(acc);
                *in_block = 0;
            }
        }
        store(acc, &lanes);
    }
}

/// The lanes in two registers.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn load_lanes(acc: &[u64; 8]) -> [core::arch::x86_64::__m256i; 2] {
    use core::arch::x86_64::*;
    let p = acc.as_ptr().cast::<__m256i>();
    // SAFETY: `acc` holds 64 bytes
    unsafe { [_mm256_loadu_si256(p), _mm256_loadu_si256(p.add(1))] }
}

/// The lanes back into `acc`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn store(acc: &mut [u64; 8], lanes: &[core::arch::x86_64::__m256i; 2]) {
    use core::arch::x86_64::*;
    // SAFETY: `acc` holds 64 bytes
    unsafe {
        _mm256_storeu_si256(acc.as_mut_ptr().cast(), lanes[0]);
        _mm256_storeu_si256(acc.as_mut_ptr().add(4).cast(), lanes[1]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bytes(n: usize) -> Vec<u8> {
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        (0..n)
            .map(|_| {
                seed = seed
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(1_442_695_040_888_963_407);
                (seed >> 56) as u8
            })
            .collect()
    }

    /// The crate's value of every length around the bounds (the short
    /// input, a stripe, a held buffer, a block), cut into pieces of every
    /// kind, with the AVX2 stripes and without.
    #[test]
    fn the_stream_is_the_reference() {
        let data = bytes(5000);
        let lengths = (0..300).chain([
            511, 512, 513, 1023, 1024, 1025, 1087, 1088, 1089, 2047, 2048, 2049, 4999, 5000,
        ]);
        for n in lengths {
            let input = &data[..n];
            let expected = xxhash_rust::xxh3::xxh3_64(input);
            for simd in [false, avx2()] {
                for piece in [1, 7, 64, 65, 200, 256, 257, 1000, 5000] {
                    let mut s = Stream {
                        avx2: simd,
                        ..Stream::default()
                    };
                    input.chunks(piece).for_each(|p| s.write(p));
                    assert_eq!(
                        s.value(),
                        expected,
                        "length {n} pieces of {piece} avx2 {simd}"
                    );
                }
                // pieces of changing sizes, an empty one among them
                let mut s = Stream {
                    avx2: simd,
                    ..Stream::default()
                };
                let (mut at, mut size) = (0, 0);
                while at < n {
                    let end = (at + size).min(n);
                    s.write(&input[at..end]);
                    at = end;
                    size = (size * 7 + 3) % 300;
                }
                assert_eq!(s.value(), expected, "length {n} mixed pieces avx2 {simd}");
            }
        }
    }
}
