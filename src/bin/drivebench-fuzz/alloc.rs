//! The counting global allocator: live bytes, the peak of the running case,
//! and the per-case memory cap.
//!
//! While a case is armed ([`arm`]), an allocation that would take the
//! case's live bytes over the cap is refused *before* anything is
//! allocated: the allocator tells the hook set by [`on_refuse`] and
//! returns null. Rust aborts on a null allocation, so the worker dies; the
//! supervisor reads the note and the input from the shared case file.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering::Relaxed};
use std::sync::OnceLock;

/// The per-case cap, bytes (512 MiB).
pub const CAP_BYTES: usize = 512 << 20;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static CASE_BASE: AtomicUsize = AtomicUsize::new(0);
static CASE_PEAK: AtomicUsize = AtomicUsize::new(0);
static ARMED: AtomicBool = AtomicBool::new(false);
/// Told of a refused request, before the null is returned.
static ON_REFUSE: OnceLock<fn(usize)> = OnceLock::new();

/// `System`, counted and capped.
pub struct Counting;

impl Counting {
    fn admit(size: usize) -> bool {
        let live = LIVE.fetch_add(size, Relaxed) + size;
        if ARMED.load(Relaxed) {
            let used = live.saturating_sub(CASE_BASE.load(Relaxed));
            if used > CAP_BYTES {
                LIVE.fetch_sub(size, Relaxed);
                ARMED.store(false, Relaxed);
                if let Some(f) = ON_REFUSE.get() {
                    f(size);
                }
                return false;
            }
            CASE_PEAK.fetch_max(used, Relaxed);
        }
        true
    }
}

// SAFETY: every call is forwarded to `System`; the counters are atomics.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if !Self::admit(layout.size()) {
            return std::ptr::null_mut();
        }
        System.alloc(layout)
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if !Self::admit(layout.size()) {
            return std::ptr::null_mut();
        }
        System.alloc_zeroed(layout)
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size(), Relaxed);
        System.dealloc(ptr, layout)
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let old = layout.size();
        if new_size > old && !Self::admit(new_size - old) {
            return std::ptr::null_mut();
        }
        let p = System.realloc(ptr, layout, new_size);
        if p.is_null() {
            if new_size > old {
                LIVE.fetch_sub(new_size - old, Relaxed);
            }
        } else if new_size < old {
            LIVE.fetch_sub(old - new_size, Relaxed);
        }
        p
    }
}

/// Sets the function told of a refused request (it must not allocate).
pub fn on_refuse(f: fn(usize)) {
    let _ = ON_REFUSE.set(f);
}

/// Starts a case: its memory is counted from the current live bytes.
pub fn arm() {
    let live = LIVE.load(Relaxed);
    CASE_BASE.store(live, Relaxed);
    CASE_PEAK.store(0, Relaxed);
    ARMED.store(true, Relaxed);
}

/// Ends a case; returns its peak, bytes above what was live at [`arm`].
pub fn disarm() -> usize {
    ARMED.store(false, Relaxed);
    CASE_PEAK.load(Relaxed)
}
