//! Every input under `tests/fuzz_regressions/<target>/` (the minimal input
//! of a crash `drivebench-fuzz` found, see `docs/fuzzing.md`) goes through
//! its target again: it must be accepted or rejected, never panic.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;

#[path = "../../src/bin/drivebench-fuzz/targets.rs"]
#[allow(dead_code)]
mod targets;

/// The regression inputs of `target`, sorted.
fn inputs(target: &str) -> Vec<PathBuf> {
    let dir = targets::repo_root()
        .join("tests/fuzz_regressions")
        .join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    files.retain(|f| f.extension().is_some_and(|e| e == "bin"));
    files.sort();
    files
}

fn replay(target: &str) {
    for file in inputs(target) {
        let bytes = std::fs::read(&file).unwrap();
        let r = catch_unwind(AssertUnwindSafe(|| targets::run(target, &bytes)));
        assert!(r.is_ok(), "{} panics the {target} reader", file.display());
    }
}

#[test]
fn golden_regressions() {
    replay("golden");
}

#[test]
fn calibration_regressions() {
    replay("calibration");
}

#[test]
fn scenario_regressions() {
    replay("scenario");
}

#[test]
fn vehicle_regressions() {
    replay("vehicle");
}

#[test]
fn profile_regressions() {
    replay("profile");
}

#[test]
fn csv_log_regressions() {
    replay("csv-log");
}

#[test]
fn candump_regressions() {
    replay("candump");
}

#[test]
fn import_mapping_regressions() {
    replay("import-mapping");
}

/// Inputs that crashed the `mcap` crate's reader (a 1.9 GB string length
/// preallocated, a 7e18-byte chunk allocated, reads past the end of a
/// buffer, a capacity overflow, slice indexes out of range); the strict
/// reader (`src/recording/mcap_reader.rs`) refuses each of them.
#[test]
fn mcap_regressions() {
    replay("mcap");
}
