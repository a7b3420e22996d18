//! Series too long to hold, for what needs a second pass over a whole
//! drive (a median, a variance about a mean): kept in memory up to
//! [`BUFFER_WORDS`] words, then spilled in order to an unnamed temporary
//! file (unlinked as soon as it is opened: nothing is left behind, whatever
//! happens) and read back in order as often as asked. Memory stays a
//! buffer's worth whatever the drive's length; what is read back is the
//! words pushed, bit for bit, so a result computed from them is the one
//! computed from a series held whole.

use std::fs::File;
use std::os::unix::fs::FileExt;
use std::path::Path;

/// Words held before the first spill, and between spills.
pub const BUFFER_WORDS: usize = 1 << 16;

/// An unnamed read-write file in the system's temporary directory, else
/// in `dir`: created, then unlinked at once.
pub fn unnamed_file(dir: &Path) -> std::io::Result<File> {
    static SEQ: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let seq = SEQ.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let name = format!(".drivebench-spill-{}-{seq}", std::process::id());
    let at = |d: &Path| {
        let path = d.join(&name);
        let f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .open(&path)?;
        std::fs::remove_file(&path)?;
        Ok::<_, std::io::Error>(f)
    };
    at(&std::env::temp_dir()).or_else(|_| at(dir))
}

/// A series of 64-bit words, pushed in order, read back in order.
#[derive(Debug, Default)]
pub struct Spilled {
    /// The words not yet spilled (all of them while in memory).
    head: Vec<u64>,
    file: Option<File>,
    /// Words in the file.
    spilled: u64,
    /// No file could be made or written: the rest stays in memory.
    in_memory: bool,
}

impl Spilled {
    pub fn new() -> Spilled {
        Spilled::default()
    }

    /// Words pushed.
    pub fn len(&self) -> usize {
        self.spilled as usize + self.head.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    #[inline]
    pub fn push(&mut self, word: u64) {
        self.head.push(word);
        if self.head.len() >= BUFFER_WORDS && !self.in_memory {
            self.spill();
        }
    }

    fn spill(&mut self) {
        if self.file.is_none() {
            match unnamed_file(&std::env::temp_dir()) {
                Ok(f) => self.file = Some(f),
                Err(_) => {
                    self.in_memory = true;
                    return;
                }
            }
        }
        let f = self.file.as_ref().expect("made above");
        // written a piece at a time through a small buffer: a copy of the
        // whole head (512 KiB) was a transient only long drives reach
        let mut piece = [0u8; 8 * 1024];
        let mut at = self.spilled * 8;
        let written = self.head.chunks(piece.len() / 8).all(|words| {
            let bytes = &mut piece[..words.len() * 8];
            for (b, w) in bytes.chunks_exact_mut(8).zip(words) {
                b.copy_from_slice(&w.to_le_bytes());
            }
            let ok = f.write_all_at(bytes, at).is_ok();
            at += bytes.len() as u64;
            ok
        });
        if written {
            self.spilled += self.head.len() as u64;
            self.head.clear();
        } else {
            // a full disk: what is spilled stays there, the rest here
            self.in_memory = true;
        }
    }

    /// The words, in order.
    pub fn iter(&self) -> SpilledIter<'_> {
        self.iter_first(self.len())
    }

    /// The first `n` words (all, if fewer), in order: [`Spilled::iter`]
    /// with `take(n)` in it, so a fold over them still runs a chunk at a
    /// time ([`SpilledIter`]'s `fold`; `take`'s went word by word).
    pub fn iter_first(&self, n: usize) -> SpilledIter<'_> {
        SpilledIter {
            of: self,
            chunk: Vec::new(),
            at_chunk: 0,
            next_word: 0,
            end: (n as u64).min(self.len() as u64),
        }
    }
}

/// [`Spilled::iter`]: the spilled words a chunk at a time, then the held
/// ones. A spilled word that cannot be read back (the temporary file gone
/// bad under a running replay) ends the series there.
#[derive(Debug)]
pub struct SpilledIter<'a> {
    of: &'a Spilled,
    chunk: Vec<u64>,
    at_chunk: usize,
    /// The next word's index in the series.
    next_word: u64,
    /// The index the words end before.
    end: u64,
}

impl SpilledIter<'_> {
    /// Reads the next chunk of spilled words (`next_word` is a spilled
    /// one, the chunk in hand used up); false where it cannot be read.
    fn refill(&mut self) -> bool {
        let s = self.of;
        let n = (s.spilled - self.next_word).min(BUFFER_WORDS as u64) as usize;
        let mut bytes = vec![0u8; n * 8];
        let Some(file) = s.file.as_ref() else {
            return false;
        };
        if file.read_exact_at(&mut bytes, self.next_word * 8).is_err() {
            return false;
        }
        self.chunk.clear();
        self.chunk.extend(
            bytes
                .chunks_exact(8)
                .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes"))),
        );
        self.at_chunk = 0;
        true
    }
}

impl Iterator for SpilledIter<'_> {
    type Item = u64;

    #[inline]
    fn next(&mut self) -> Option<u64> {
        let s = self.of;
        if self.next_word >= self.end {
            return None;
        }
        if self.next_word >= s.spilled {
            let i = (self.next_word - s.spilled) as usize;
            let w = *s.head.get(i)?;
            self.next_word += 1;
            return Some(w);
        }
        if self.at_chunk == self.chunk.len() && !self.refill() {
            return None;
        }
        let w = self.chunk[self.at_chunk];
        self.at_chunk += 1;
        self.next_word += 1;
        Some(w)
    }

    /// The words as [`SpilledIter::next`] gives them, a slice at a time:
    /// the chunk read back, then the held words, each in one loop (the
    /// passes of a median and of the noise variances, which went word by
    /// word through `next`'s tests).
    fn fold<B, F: FnMut(B, u64) -> B>(mut self, init: B, mut f: F) -> B {
        let mut acc = init;
        let s = self.of;
        while self.next_word < self.end.min(s.spilled) {
            if self.at_chunk == self.chunk.len() && !self.refill() {
                return acc;
            }
            let left = (self.end.min(s.spilled) - self.next_word) as usize;
            let words = &self.chunk[self.at_chunk..];
            let words = &words[..words.len().min(left)];
            for &w in words {
                acc = f(acc, w);
            }
            self.at_chunk += words.len();
            self.next_word += words.len() as u64;
        }
        if self.next_word < self.end {
            let from = (self.next_word - s.spilled) as usize;
            let to = ((self.end - s.spilled) as usize).min(s.head.len());
            for &w in s.head.get(from..to).unwrap_or(&[]) {
                acc = f(acc, w);
            }
        }
        acc
    }
}

/// `x`'s place in [`f64::total_cmp`]'s order, as an unsigned integer.
#[inline]
pub fn order_key(x: f64) -> u64 {
    let b = x.to_bits() as i64;
    let t = b ^ ((((b >> 63) as u64) >> 1) as i64);
    (t as u64) ^ (1 << 63)
}

/// The f64 whose [`order_key`] is `key`.
pub fn from_order_key(key: u64) -> f64 {
    let t = (key ^ (1 << 63)) as i64;
    f64::from_bits((t ^ ((((t >> 63) as u64) >> 1) as i64)) as u64)
}

/// Bits of a key each pass of [`OrderStatistic`] looks at.
const DIGIT_BITS: u32 = 16;

/// An exact order statistic of a long series of f64s in bounded memory:
/// the values spilled ([`Spilled`]) as their [`order_key`]s, a histogram
/// of the keys' top 16 bits kept as they come; at the end, a radix select
/// narrows the bucket holding the rank 16 bits at a time, reading the
/// spill again for each (at most three more passes). The value found is
/// the one a sort of the whole series by [`f64::total_cmp`] puts at that
/// rank, bit for bit.
#[derive(Debug, Default)]
pub struct OrderStatistic {
    keys: Spilled,
    top: Vec<u32>,
}

impl OrderStatistic {
    pub fn new() -> OrderStatistic {
        OrderStatistic::default()
    }

    pub fn len(&self) -> usize {
        self.keys.len()
    }

    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }

    #[inline]
    pub fn push(&mut self, x: f64) {
        if self.top.is_empty() {
            self.top = vec![0; 1 << DIGIT_BITS];
        }
        let key = order_key(x);
        self.top[(key >> (64 - DIGIT_BITS)) as usize] += 1;
        self.keys.push(key);
    }

    /// The value at `rank` (0-based) in ascending order; `None` past the
    /// end.
    pub fn at_rank(&self, rank: usize) -> Option<f64> {
        if rank >= self.len() {
            return None;
        }
        let mut rank = rank as u64;
        let mut prefix = 0u64;
        let mut known_bits = 0u32;
        let mut hist: Vec<u64> = self.top.iter().map(|&c| u64::from(c)).collect();
        loop {
            let mut digit = 0;
            for (d, &c) in hist.iter().enumerate() {
                if rank < c {
                    digit = d as u64;
                    break;
                }
                rank -= c;
            }
            known_bits += DIGIT_BITS;
            prefix |= digit << (64 - known_bits);
            if known_bits == 64 {
                return Some(from_order_key(prefix));
            }
            let shift = 64 - known_bits;
            hist.iter_mut().for_each(|c| *c = 0);
            self.keys.iter().for_each(|key| {
                if key >> shift == prefix >> shift {
                    hist[((key >> (shift - DIGIT_BITS)) & 0xffff) as usize] += 1;
                }
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_spilled_series_reads_back_as_pushed() {
        let mut s = Spilled::new();
        let n = 3 * BUFFER_WORDS + 17;
        for i in 0..n as u64 {
            s.push(i.wrapping_mul(0x9e37_79b9_7f4a_7c15));
        }
        assert!(s.spilled > 0);
        assert_eq!(s.len(), n);
        for _ in 0..2 {
            let back: Vec<u64> = s.iter().collect();
            assert_eq!(back.len(), n);
            assert!(back
                .iter()
                .enumerate()
                .all(|(i, &w)| w == (i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)));
        }
    }

    /// A fold over the first `k` words, from the start or part-way through,
    /// gives the words `next` gives, across the chunk bounds and into the
    /// held words.
    #[test]
    fn a_fold_gives_the_words_next_gives() {
        let mut s = Spilled::new();
        let n = 3 * BUFFER_WORDS + 17;
        let word = |i: u64| i.wrapping_mul(0x9e37_79b9_7f4a_7c15);
        (0..n as u64).for_each(|i| s.push(word(i)));
        let b = BUFFER_WORDS;
        for k in [0, 1, b - 1, b, b + 1, 3 * b, 3 * b + 1, n - 1, n, n + 5] {
            for skip in [0, 1, b - 1, b + 2, 3 * b + 3] {
                let mut it = s.iter_first(k);
                let mut by_next = Vec::new();
                for _ in 0..skip {
                    by_next.extend(it.next());
                }
                let mut by_fold = by_next.clone();
                let rest = s.iter_first(k).skip(skip.min(k));
                rest.for_each(|w| by_next.push(w));
                it.for_each(|w| by_fold.push(w));
                let expected: Vec<u64> = (0..k.min(n) as u64).map(word).collect();
                assert_eq!(by_fold, expected, "k {k} skip {skip}");
                assert_eq!(by_next.len(), expected.len(), "k {k} skip {skip}");
            }
        }
    }

    /// The radix select finds what a sort by `total_cmp` puts at each rank,
    /// with many equal values, both zeros, infinities and spilled keys.
    #[test]
    fn the_order_statistic_is_the_sorted_series_at_its_rank() {
        let mut values: Vec<f64> = (0..(2 * BUFFER_WORDS + 5))
            .map(|i| {
                let x = ((i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) >> 40) as f64;
                match i % 11 {
                    0 => 1.5,
                    1 => -0.0,
                    2 => 0.0,
                    3 => -x * 1e-3,
                    4 => f64::INFINITY,
                    _ => x / 7.0,
                }
            })
            .collect();
        let mut o = OrderStatistic::new();
        values.iter().for_each(|&x| o.push(x));
        values.sort_by(f64::total_cmp);
        for rank in [0, 1, values.len() / 2, values.len() / 3, values.len() - 1] {
            let got = o.at_rank(rank).unwrap();
            assert_eq!(got.to_bits(), values[rank].to_bits(), "rank {rank}");
        }
        assert_eq!(o.at_rank(values.len()), None);
        for x in [0.0, -0.0, 1.0, -2.5, f64::MAX, f64::MIN_POSITIVE] {
            assert_eq!(from_order_key(order_key(x)).to_bits(), x.to_bits());
        }
    }
}
