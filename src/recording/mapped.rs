//! A recording file's bytes without holding them: on Unix the file is
//! mapped read-only, and the reader gives back the pages it has passed
//! ([`Mapped::release`], `madvise(MADV_DONTNEED)`), so resident memory stays
//! a few chunks whatever the file's size (the pages are the kernel's page
//! cache, read again from there if they are touched again). Elsewhere the
//! bytes are read into memory.
//!
//! The file must not be truncated while it is mapped (the mapping would
//! fault); every byte read is still checked by its CRC before use.

use std::path::Path;
use std::sync::Mutex;

/// How far behind a faulting read the kernel may map cached pages back
/// into the process: its fault-around maps the whole page-cache folio
/// around the fault (Linux 6.18 maps a large folio whole), up to 2 MiB.
const FAULT_AROUND: usize = 2 << 20;

/// A file's bytes, mapped (a regular file on Unix) or read.
pub struct Mapped {
    /// The mapping's address and length.
    map: Option<(*mut u8, usize)>,
    /// The bytes, when not mapped.
    owned: Vec<u8>,
    /// The last range given back: a range that starts at its end continues
    /// it (see [`Mapped::release`]).
    released: Mutex<(usize, usize)>,
}

// the mapping is read-only and owned: sharing it between threads is
// sharing a `&[u8]`
unsafe impl Send for Mapped {}
unsafe impl Sync for Mapped {}

impl Mapped {
    /// Maps `path`; reads it when it is no regular file, is empty, or the
    /// platform has no mapping (the errors are then those of reading it).
    pub fn open(path: &Path) -> std::io::Result<Mapped> {
        let read = || {
            Ok(Mapped {
                map: None,
                owned: std::fs::read(path)?,
                released: Mutex::new((0, 0)),
            })
        };
        #[cfg(unix)]
        {
            use std::os::unix::io::AsRawFd;
            let Ok(file) = std::fs::File::open(path) else {
                return read();
            };
            let meta = file.metadata()?;
            let Ok(len) = usize::try_from(meta.len()) else {
                return read();
            };
            if !meta.is_file() || len == 0 {
                return read();
            }
            // SAFETY: a fresh private read-only mapping of an open file;
            // checked against MAP_FAILED, unmapped on drop
            let ptr = unsafe {
                libc::mmap(
                    std::ptr::null_mut(),
                    len,
                    libc::PROT_READ,
                    libc::MAP_PRIVATE,
                    file.as_raw_fd(),
                    0,
                )
            };
            if ptr == libc::MAP_FAILED {
                return read();
            }
            // Mapped a page at a time (and 64 KiB of fault-around), never
            // a 2 MiB page-cache folio at once: a folio mapped whole by one
            // touch is resident until every byte of it is released, and a
            // file read often enough to sit in the page cache as 2 MiB
            // folios had two or three of them resident behind and ahead of
            // the reader (4-6 MB against 1-2 MB for a fresh file: the peak
            // RSS of a replay grew with how the page cache held the file).
            // Advice only: an error leaves the mapping as it was.
            // SAFETY: our own fresh mapping, whole
            unsafe {
                libc::madvise(ptr, len, libc::MADV_NOHUGEPAGE);
            }
            Ok(Mapped {
                map: Some((ptr as *mut u8, len)),
                owned: Vec::new(),
                released: Mutex::new((0, 0)),
            })
        }
        #[cfg(not(unix))]
        read()
    }

    /// The file's bytes.
    pub fn bytes(&self) -> &[u8] {
        match self.map {
            // SAFETY: the mapping is `len` readable bytes for our life
            Some((ptr, len)) => unsafe { std::slice::from_raw_parts(ptr, len) },
            None => &self.owned,
        }
    }

    /// Gives back the resident pages wholly inside `start..end` (bytes the
    /// reader has passed); reading them again later still works.
    ///
    /// A range that starts where the previous one ended continues it, and
    /// the previous range is given back again with it: the page it starts
    /// inside was passed, and the kernel's fault-around (64 KiB by default)
    /// maps cached pages just behind a faulting read back into the process.
    /// Without that, resident memory grew with the file: `replay --json`
    /// peaked at 33.6 / 37.0 / 38.0 MB on drives of 10 min / 1 h / 4 h, and
    /// 34.0 / 34.7 / 33.5 MB with it.
    ///
    /// Two readers release (the walk behind itself, and the thread that
    /// decompresses chunks ahead of it each chunk it has read), so a range
    /// often continues none: every range is given back from the
    /// [`FAULT_AROUND`] boundary at or before its start (bytes there the
    /// walk has not reached are read again when it does). Without that,
    /// what fault-around mapped behind each range's start stayed: the
    /// recording's resident pages grew by about 170 KiB a chunk, 55 MB on
    /// a 1 h drive.
    pub fn release(&self, start: usize, end: usize) {
        let from = {
            let mut last = self.released.lock().unwrap_or_else(|e| e.into_inner());
            let from = if last.1 == start { last.0 } else { start };
            *last = (start, end);
            from.min(start / FAULT_AROUND * FAULT_AROUND)
        };
        #[cfg(unix)]
        if let Some((ptr, len)) = self.map {
            // SAFETY: sysconf has no preconditions
            let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
            let page = usize::try_from(page).unwrap_or(65536).max(1);
            let from = from.div_ceil(page) * page;
            let to = end.min(len) / page * page;
            if to > from {
                // SAFETY: a page-aligned range inside our own mapping;
                // MADV_DONTNEED on a private read-only file mapping only
                // drops the pages (they are read again from the file)
                unsafe {
                    libc::madvise(
                        ptr.add(from) as *mut libc::c_void,
                        to - from,
                        libc::MADV_DONTNEED,
                    );
                }
            }
        }
        #[cfg(not(unix))]
        let _ = (from, end);
    }
}

impl Drop for Mapped {
    fn drop(&mut self) {
        #[cfg(unix)]
        if let Some((ptr, len)) = self.map {
            // SAFETY: our own mapping, unmapped once
            unsafe {
                libc::munmap(ptr as *mut libc::c_void, len);
            }
        }
    }
}
