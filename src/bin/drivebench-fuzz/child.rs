//! Running work in a forked child, so that a case that aborts (memory cap,
//! time limit, a real abort) kills only the child: the parent keeps its
//! loaded seeds and carries on from the next case at the cost of a fork.

/// How a child ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    Code(i32),
    Signal(i32),
}

/// Runs `f` in a forked child and waits for it; `f`'s value is the child's
/// exit code. The caller must be single-threaded (the supervisor is).
#[cfg(unix)]
pub fn run_in_child(f: impl FnOnce() -> i32) -> Exit {
    use std::io::Write as _;
    let _ = std::io::stdout().flush();
    let _ = std::io::stderr().flush();
    // SAFETY: the supervisor has no other threads; the child only runs `f`
    // and leaves with _exit.
    let pid = unsafe { libc::fork() };
    assert!(pid >= 0, "fork: {}", std::io::Error::last_os_error());
    if pid == 0 {
        let code = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or(101);
        let _ = std::io::stdout().flush();
        let _ = std::io::stderr().flush();
        // SAFETY: ends the child without running the parent's exit handlers.
        unsafe { libc::_exit(code) };
    }
    let mut status = 0;
    // SAFETY: waits for the child just forked.
    unsafe { libc::waitpid(pid, &mut status, 0) };
    if libc::WIFEXITED(status) {
        Exit::Code(libc::WEXITSTATUS(status))
    } else {
        Exit::Signal(libc::WTERMSIG(status))
    }
}

/// Without fork the work runs in process: a death ends the fuzzer.
#[cfg(not(unix))]
pub fn run_in_child(f: impl FnOnce() -> i32) -> Exit {
    Exit::Code(f())
}

/// The largest resident set of any child so far, KiB.
#[cfg(unix)]
pub fn max_rss_kib() -> u64 {
    // SAFETY: getrusage fills the struct it is given.
    unsafe {
        let mut u: libc::rusage = std::mem::zeroed();
        libc::getrusage(libc::RUSAGE_CHILDREN, &mut u);
        u.ru_maxrss.max(0) as u64
    }
}

#[cfg(not(unix))]
pub fn max_rss_kib() -> u64 {
    0
}
