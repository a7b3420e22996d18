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

    /// [`Fnv1a::write_i32s`] of each block into its own hash, four hashes
    /// at a time: FNV is one multiply per byte on a chain, so one chain
    /// leaves the multiplier idle most cycles; four interleaved fill it.
    pub fn write_i32s_each(hashes: &mut [Fnv1a], blocks: &[&[i32]]) {
        assert_eq!(hashes.len(), blocks.len(), "a hash per block");
        const P: u64 = 0x0100_0000_01b3;
        for (hs, bs) in hashes.chunks_mut(4).zip(blocks.chunks(4)) {
            let common = if hs.len() == 4 {
                let n = bs.iter().map(|b| b.len()).min().unwrap_or(0);
                let mut h = [hs[0].0, hs[1].0, hs[2].0, hs[3].0];
                let rows = bs[0][..n].iter().zip(&bs[1][..n]);
                let rows = rows.zip(&bs[2][..n]).zip(&bs[3][..n]);
                for (((&a, &b), &c), &d) in rows {
                    let words = [a, b, c, d].map(i32::to_le_bytes);
                    for i in 0..4 {
                        for (h, w) in h.iter_mut().zip(&words) {
                            *h = (*h ^ w[i] as u64).wrapping_mul(P);
                        }
                    }
                }
                for (f, h) in hs.iter_mut().zip(h) {
                    f.0 = h;
                }
                n
            } else {
                0
            };
            for (h, b) in hs.iter_mut().zip(bs) {
                h.write_i32s(&b[common..]);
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
