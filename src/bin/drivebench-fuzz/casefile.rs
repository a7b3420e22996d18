//! The case file: a small file shared (memory-mapped on Unix) between a
//! forked worker and its supervisor, holding the worker's counters and the input
//! of the case it is running. When the worker dies (memory cap, time
//! limit, abort), the supervisor reads from it which input killed it.

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering::SeqCst};

/// Largest input a case may have, bytes (mutations are capped to it).
pub const MAX_INPUT: usize = 4 << 20;
const HEADER: usize = 128;
/// Room for the signature of a death (where the refused allocation came
/// from), after the header.
const SIGNATURE: usize = 256;
const INPUT_AT: usize = HEADER + SIGNATURE;
const SIZE: usize = INPUT_AT + MAX_INPUT;

/// Why a worker stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reason {
    None = 0,
    /// An allocation would have taken the case over the memory cap.
    MemoryCap = 1,
    /// The case ran over the time limit.
    Timeout = 2,
}

/// Counter slots of the header (u64 words).
#[derive(Clone, Copy)]
pub enum Slot {
    /// Index of the running (or last) case.
    Case = 0,
    /// Cases completed.
    Execs = 1,
    /// Largest per-case peak, bytes.
    PeakBytes = 2,
    Reason = 3,
    /// The refused allocation request, bytes.
    Refused = 4,
    InputLen = 5,
    /// Panics caught.
    Panics = 6,
    /// Slowest case, ns.
    SlowestNs = 7,
    /// A hash of the innermost frames of the refused allocation.
    StackHash = 8,
    /// Non-zero: name the refused allocation's frames (slow) in the
    /// signature.
    Classify = 9,
    /// Cases the target accepted (`Ok`).
    Accepted = 10,
}

/// The mapped file (a handle: copies share the mapping, which lives as
/// long as the process and is inherited by forked workers).
#[derive(Clone, Copy)]
pub struct CaseFile {
    base: *mut u8,
}

// SAFETY: the mapping lives for the process; words are accessed as atomics
// and the input only by the thread running cases (and, after it stops, the
// watchdog that reads nothing but the header).
unsafe impl Send for CaseFile {}
unsafe impl Sync for CaseFile {}

impl CaseFile {
    /// Creates (or reuses) and maps the case file at `path`.
    pub fn open(path: &Path) -> std::io::Result<CaseFile> {
        let f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)?;
        f.set_len(SIZE as u64)?;
        Ok(CaseFile { base: map(&f)? })
    }

    /// The handle of a mapping by its address (see [`CaseFile::address`]).
    pub fn at(address: usize) -> CaseFile {
        CaseFile {
            base: address as *mut u8,
        }
    }

    /// The mapping's address.
    pub fn address(&self) -> usize {
        self.base as usize
    }

    fn word(&self, i: usize) -> &AtomicU64 {
        assert!(i < HEADER / 8);
        // SAFETY: the header is 8 aligned u64 words at the mapping's start.
        unsafe { &*(self.base.cast::<AtomicU64>().add(i)) }
    }

    pub fn get(&self, slot: Slot) -> u64 {
        self.word(slot as usize).load(SeqCst)
    }

    pub fn set(&self, slot: Slot, v: u64) {
        self.word(slot as usize).store(v, SeqCst)
    }

    /// Clears the counters and the signature.
    pub fn reset(&self) {
        for i in 0..HEADER / 8 {
            self.word(i).store(0, SeqCst);
        }
        self.set_signature("");
    }

    /// Notes where a death came from (truncated to the room there is).
    pub fn set_signature(&self, s: &str) {
        let b = &s.as_bytes()[..s.len().min(SIGNATURE - 1)];
        // SAFETY: SIGNATURE bytes after the header, inside the mapping.
        unsafe {
            std::ptr::copy_nonoverlapping(b.as_ptr(), self.base.add(HEADER), b.len());
            *self.base.add(HEADER + b.len()) = 0;
        }
    }

    /// The signature last noted.
    pub fn signature(&self) -> String {
        // SAFETY: as in `set_signature`.
        let b = unsafe { std::slice::from_raw_parts(self.base.add(HEADER), SIGNATURE) };
        let n = b.iter().position(|&c| c == 0).unwrap_or(SIGNATURE);
        String::from_utf8_lossy(&b[..n]).into_owned()
    }

    pub fn reason(&self) -> Reason {
        match self.get(Slot::Reason) {
            1 => Reason::MemoryCap,
            2 => Reason::Timeout,
            _ => Reason::None,
        }
    }

    /// Records the input of case `case` before it runs.
    pub fn begin(&self, case: u64, input: &[u8]) {
        let n = input.len().min(MAX_INPUT);
        // SAFETY: n ≤ MAX_INPUT bytes after the header, inside the mapping.
        unsafe { std::ptr::copy_nonoverlapping(input.as_ptr(), self.base.add(INPUT_AT), n) };
        self.set(Slot::InputLen, n as u64);
        self.set(Slot::Case, case);
    }

    /// The input last recorded by [`CaseFile::begin`].
    pub fn input(&self) -> Vec<u8> {
        let n = (self.get(Slot::InputLen) as usize).min(MAX_INPUT);
        // SAFETY: as in `begin`.
        unsafe { std::slice::from_raw_parts(self.base.add(INPUT_AT), n) }.to_vec()
    }
}

#[cfg(unix)]
fn map(f: &std::fs::File) -> std::io::Result<*mut u8> {
    use std::os::fd::AsRawFd;
    // SAFETY: a shared read-write mapping of a file of SIZE bytes.
    let p = unsafe {
        libc::mmap(
            std::ptr::null_mut(),
            SIZE,
            libc::PROT_READ | libc::PROT_WRITE,
            libc::MAP_SHARED,
            f.as_raw_fd(),
            0,
        )
    };
    if p == libc::MAP_FAILED {
        return Err(std::io::Error::last_os_error());
    }
    Ok(p.cast())
}

/// Without mmap the worker's memory is private: a dead worker's input is
/// lost, but in-process checks (panics) still work.
#[cfg(not(unix))]
fn map(_f: &std::fs::File) -> std::io::Result<*mut u8> {
    Ok(Box::leak(vec![0u64; SIZE / 8].into_boxed_slice())
        .as_mut_ptr()
        .cast())
}
