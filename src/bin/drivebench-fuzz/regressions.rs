//! Regression inputs: each crash's minimal input, stored as
//! `tests/fuzz_regressions/<target>/<hash>.bin` (the hash of its bytes),
//! replayed by `tests/library/fuzz_regressions.rs`.

use std::path::PathBuf;

use drivebench::golden::trace_file::fnv1a;

use crate::targets::repo_root;

/// The directory of a target's regression inputs.
pub fn dir(target: &str) -> PathBuf {
    repo_root()
        .join("tests")
        .join("fuzz_regressions")
        .join(target)
}

/// Reports a crash and, when `write`, stores its minimal input.
pub fn record(target: &str, input: &[u8], what: &str, write: bool) -> Option<PathBuf> {
    let file = dir(target).join(format!("{:016x}.bin", fnv1a(input.iter().copied())));
    eprintln!(
        "[{target}] CRASH ({what}); minimal input {} bytes{}",
        input.len(),
        if write {
            format!(" -> {}", file.display())
        } else {
            String::new()
        }
    );
    if !write {
        return None;
    }
    let written = std::fs::create_dir_all(dir(target)).and_then(|()| std::fs::write(&file, input));
    match written {
        Ok(()) => Some(file),
        Err(e) => {
            eprintln!("[{target}] cannot write {}: {e}", file.display());
            None
        }
    }
}
