//! FNV-1a 64, the hash of every identity drivebench stores: a recording's
//! content hash, a trace's hash, a golden file's checksum, a calibration's
//! hash, the build's code and synthesis versions (`build.rs` computes the
//! same function). Byte-serial by definition; the stored values depend on
//! it, so it is not swapped for a faster hash without re-blessing.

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

    /// The hash as 16 hex digits, as goldens store it.
    pub fn hex(&self) -> String {
        format!("{:016x}", self.0)
    }
}
