//! The hashes of the identities drivebench stores.
//!
//! - FNV-1a 64: a calibration's hash, the build's code and synthesis
//!   versions (`build.rs` computes the same function), an imported log's
//!   `source_fnv1a64`, and in goldens written before trace schema 4 the
//!   trace hash and file checksum (before schema 5 the recording hash).
//!   Byte-serial by definition: one multiply per byte on one chain, about
//!   1 byte per 4 cycles.
//! - XXH3-64 (seed 0, the `xxhash` reference's `XXH3_64bits`, which
//!   Python's `xxhash.xxh3_64` computes too): the trace hash and the golden
//!   file checksum from trace schema 4 on, the recording's content hash
//!   from schema 5 on ([`Xxh3`]). A hash designed for
//!   word- and lane-parallel input (eight 64-bit lanes per 64-byte stripe):
//!   about 10x faster than FNV here, which made it the slowest part of
//!   `replay --json` and `check` (12-16 % of their CPU).

/// FNV-1a, 64 bit.
pub fn fnv1a(bytes: impl IntoIterator<Item = u8>) -> u64 {
    let mut h = Fnv1a::new();
    for b in bytes {
        h.write_u8(b);
    }
    h.0
}

/// FNV-1a 64 fed piece by piece: the same value as [`fnv1a`] over the
/// pieces one after the other.
#[derive(Debug, Clone, Copy)]
pub struct Fnv1a(u64);

impl Default for Fnv1a {
    fn default() -> Self {
        Self::new()
    }
}

impl Fnv1a {
    pub fn new() -> Fnv1a {
        Fnv1a(0xcbf2_9ce4_8422_2325)
    }

    #[inline(always)]
    pub fn write_u8(&mut self, b: u8) {
        self.0 ^= b as u64;
        self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
    }

    /// Values as their little-endian bytes, in order (a trace's hash input).
    pub fn write_i32s(&mut self, values: &[i32]) {
        for v in values {
            for b in v.to_le_bytes() {
                self.write_u8(b);
            }
        }
    }

    /// Bytes, in order.
    pub fn write_bytes(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u8(b);
        }
    }

    /// The hash value.
    pub fn value(&self) -> u64 {
        self.0
    }

    /// The hash as 16 hex digits, as goldens store it.
    pub fn hex(&self) -> String {
        format!("{:016x}", self.0)
    }
}

/// XXH3-64 (seed 0) fed piece by piece: the same value as `xxh3_64` over
/// the pieces one after the other. The trace hash and the golden file
/// checksum of trace schema 4 (see the module doc).
#[derive(Clone, Default)]
pub struct Xxh3(Box<crate::util::xxh3::Stream>);

impl std::fmt::Debug for Xxh3 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Xxh3({:016x})", self.value())
    }
}

/// Values converted to bytes per piece of [`Xxh3::write_i32s`] (XXH3's
/// stripe is 64 bytes; a small piece keeps a call for one row cheap).
#[cfg(not(target_endian = "little"))]
const XXH3_PIECE: usize = 64;

impl Xxh3 {
    pub fn new() -> Xxh3 {
        Xxh3::default()
    }

    /// Bytes, in order.
    pub fn write_bytes(&mut self, bytes: &[u8]) {
        self.0.write(bytes);
    }

    /// Values as their little-endian bytes, in order (a trace's hash input).
    /// On a little-endian host the values' memory is those bytes: hashed
    /// where they lie, in one piece (no copy through a buffer: with the
    /// copy, a block's hash was 29 % of the summary thread's instructions).
    #[cfg(target_endian = "little")]
    pub fn write_i32s(&mut self, values: &[i32]) {
        // SAFETY: the bytes of an `[i32]` are initialised and live as long
        // as it, and a `u8` needs no alignment
        let bytes = unsafe {
            std::slice::from_raw_parts(values.as_ptr().cast::<u8>(), std::mem::size_of_val(values))
        };
        self.0.write(bytes);
    }

    /// Values as their little-endian bytes, in order (a trace's hash input).
    #[cfg(not(target_endian = "little"))]
    pub fn write_i32s(&mut self, values: &[i32]) {
        let mut buf = [0u8; XXH3_PIECE * 4];
        for piece in values.chunks(XXH3_PIECE) {
            for (b, v) in buf.chunks_exact_mut(4).zip(piece) {
                b.copy_from_slice(&v.to_le_bytes());
            }
            self.0.write(&buf[..piece.len() * 4]);
        }
    }

    /// The hash value.
    pub fn value(&self) -> u64 {
        self.0.value()
    }

    /// The hash as 16 hex digits, as goldens store it.
    pub fn hex(&self) -> String {
        format!("{:016x}", self.value())
    }
}

/// XXH3-64 (seed 0) of `bytes`.
pub fn xxh3(bytes: &[u8]) -> u64 {
    xxhash_rust::xxh3::xxh3_64(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference's values (`xxhsum -H3`, Python's `xxhash.xxh3_64`), and
    /// the streamed hash is the one-shot one however the input is cut.
    #[test]
    fn xxh3_is_the_reference_and_streams() {
        assert_eq!(xxh3(b""), 0x2d06_8005_38d3_94c2);
        assert_eq!(xxh3(b"a"), 0xe6c6_32b6_1e96_4e1f);
        let values: Vec<i32> = (0..5000).map(|k| k * 7919 - 1_000_000).collect();
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        for cut in [0, 1, 15, 16, 63, 64, 65, 1024, 4999] {
            let mut h = Xxh3::new();
            h.write_i32s(&values[..cut]);
            h.write_i32s(&values[cut..]);
            assert_eq!(h.value(), xxh3(&bytes), "cut at {cut}");
            let mut b = Xxh3::new();
            b.write_bytes(&bytes[..cut]);
            b.write_bytes(&bytes[cut..]);
            assert_eq!(b.value(), xxh3(&bytes));
        }
    }
}
