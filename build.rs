//! Build script: two source versions.
//!
//! - `DRIVEBENCH_CODE_VERSION`, the firmware code version a golden trace
//!   records (`made_from.code_version`, golden header schema 3), so `check`
//!   can tell a drift the estimator code caused from one a calibration or a
//!   recording caused: the sources under `src/firmware`, `src/q`, `src/cpu`.
//! - `DRIVEBENCH_SYNTH_VERSION`, what a synthesised recording's bytes depend
//!   on besides its scenario and vehicle: the plant, driver, sensors, synth
//!   loop, scenario parser, MCAP writer and the locked dependency versions
//!   (`libm`, `zstd`). It keys the cache of corpus entries synthesised at
//!   check time (`corpus::synthesised`).
//!
//! A version is FNV-1a 64 over its files in sorted path order, each as its
//! `/`-separated path relative to the crate root, a NUL, its bytes (CRLF read
//! as LF, so a Windows checkout agrees) and a NUL: the same sources give the
//! same version on every machine and checkout directory.

use std::path::{Path, PathBuf};

/// The sources that make the firmware code version.
const CODE_DIRS: [&str; 3] = ["src/firmware", "src/q", "src/cpu"];
/// The sources that make the synthesis version.
const SYNTH_SOURCES: [&str; 5] = [
    "src/synth",
    "src/vehicle.rs",
    "src/recording",
    "data/vehicles",
    "Cargo.lock",
];

fn files(dir: &Path, out: &mut Vec<PathBuf>) {
    let entries = std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    for e in entries {
        let path = e.expect("a directory entry").path();
        if path.is_dir() {
            files(&path, out);
        } else {
            out.push(path);
        }
    }
}

/// FNV-1a 64 over the files under `paths` (files or directories).
fn version(root: &Path, paths: &[&str]) -> u64 {
    let mut all = Vec::new();
    for p in paths {
        println!("cargo:rerun-if-changed={p}");
        let path = root.join(p);
        if path.is_dir() {
            files(&path, &mut all);
        } else {
            all.push(path);
        }
    }
    let mut named: Vec<(String, PathBuf)> = all
        .into_iter()
        .map(|p| {
            let rel = p.strip_prefix(root).expect("under the root");
            let name: Vec<String> = rel
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect();
            (name.join("/"), p)
        })
        .collect();
    named.sort();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    for (name, path) in &named {
        let raw = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        // a CR right before an LF is dropped
        let bytes: Vec<u8> = raw
            .iter()
            .enumerate()
            .filter(|&(i, &b)| !(b == b'\r' && raw.get(i + 1) == Some(&b'\n')))
            .map(|(_, &b)| b)
            .collect();
        eat(name.as_bytes());
        eat(&[0]);
        eat(&bytes);
        eat(&[0]);
    }
    h
}

fn main() {
    let root = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").expect("cargo sets it"));
    let code = version(&root, &CODE_DIRS);
    println!("cargo:rustc-env=DRIVEBENCH_CODE_VERSION={code:016x}");
    let synth = version(&root, &SYNTH_SOURCES);
    println!("cargo:rustc-env=DRIVEBENCH_SYNTH_VERSION={synth:016x}");
    println!("cargo:rerun-if-changed=build.rs");
}
